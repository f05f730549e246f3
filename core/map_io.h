#pragma once
// Map files: the map types mirrorball writes (their projections are in
// mapgen/projection.h), and writing them: EXR (half or float) with the
// OpenEXR `envmap` attribute for the two layouts OpenEXR defines (lat-long,
// the N x 6N cube strip) and the projection's name in `mirrorball:projection`
// for every map; Radiance HDR; and sRGB previews. All writes go through
// mb::WriteImage (core/image_io.h: temporary file, then rename).

#include <map>
#include <string>
#include <vector>

#include "core/image.h"
#include "core/image_io.h"

namespace mb {

enum class MapType {
  kLatLong,              // "latlong"
  kCube,                 // "cube": OpenEXR's N x 6N strip
  kCubeHorizontalCross,  // "cube_hcross": 4N x 3N
  kCubeVerticalCross,    // "cube_vcross": 3N x 4N
  kAngular,              // "angular"
  kSphere,               // "sphere"
};

// The names in the comments above (used by the CLI and in reports).
std::string MapTypeName(MapType type);
// The inverse of MapTypeName; false (and *type untouched) for unknown names.
bool MapTypeFromName(const std::string& name, MapType* type);

enum class MapFileFormat { kExrHalf, kExrFloat, kHdr };

// Parses "exr" (half), "exr-float" / "float", "hdr"; false for anything else.
bool MapFileFormatFromName(const std::string& name, MapFileFormat* format);
std::string MapFileExtension(MapFileFormat format);

struct MapWriteOptions {
  MapFileFormat format = MapFileFormat::kExrHalf;
  // Channel names of the image; default R, G, B, A.
  std::vector<std::string> channel_names;
  // Extra header attributes (how the map was made).
  std::map<std::string, std::string> attributes;
  std::map<std::string, float> float_attributes;
  // Channels stored as 32-bit float in a half map (the density D).
  std::vector<std::string> float_channels;
  // OpenEXR compression (core/image_io.h: ExrCompressionNames()).
  std::string compression = kDefaultExrCompression;
};

// Writes one map; throws OutputError if it cannot.
void WriteMap(const std::string& path, const Image& map, MapType type,
              const MapWriteOptions& options);

// What a map file's header says about the map (empty strings where it has
// no such attribute): the attributes WriteMap writes, and OpenEXR's envmap
// attribute (as OpenImageIO names it: "LatLong Environment", "CubeFace
// Environment").
struct MapHeader {
  std::string projection;         // mirrorball:projection
  std::string textureformat;      // OpenEXR's envmap attribute
  std::string output_from_world;  // mirrorball:output_from_world
  std::string rim_band_deg;       // mirrorball:rim_band_deg
  std::string cube_face;          // mirrorball:cube_face
  std::vector<std::string> channel_names;
};
// Throws InputError naming the file when its header cannot be read.
MapHeader ReadMapHeader(const std::string& path);

// An 8-bit sRGB preview (colour channels only) of a linear map, exposure in
// stops applied; the extension picks PNG or JPEG.
void WritePreview(const std::string& path, const Image& map, double exposure_stops);

}  // namespace mb
