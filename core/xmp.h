#pragma once
// The crop settings Lightroom and Camera Raw record in a file's XMP packet
// (crs:HasCrop, crs:CropLeft/Top/Right/Bottom/Angle), read with Exiv2's XMP
// parser: an RDF property may be written as an attribute of
// rdf:Description (`<rdf:Description crs:CropLeft="0.17"/>`, as Lightroom
// exports it) or as an element (`<crs:CropLeft>0.17</crs:CropLeft>`), and
// both must give the same crop (OpenImageIO 2.4 misses the attributes of an
// empty rdf:Description). Exiv2 stays inside core/xmp.cc.

#include <optional>
#include <string>

#include "core/camera.h"

namespace mb {

// The crop an XMP packet (its RDF/XML text) records: set when crs:HasCrop is
// True and crs:CropLeft, CropTop, CropRight and CropBottom are numbers
// (crs:CropAngle 0 when absent), as the packet gives them (not checked
// against FrameCrop::IsValid). Unset otherwise, and for a packet that is not
// XML.
std::optional<FrameCrop> CropFromXmpPacket(const std::string& packet);

// The same from the XMP of an image file, for the formats Exiv2 reads (JPEG,
// TIFF, PNG, WebP, ...); unset when the file has none or Exiv2 cannot read
// it (never an error: the crop is optional metadata). Thread-safe.
std::optional<FrameCrop> ReadXmpCrop(const std::string& path);

}  // namespace mb
