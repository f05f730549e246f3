#include "core/map_io.h"

#include <algorithm>

#include <OpenImageIO/imageio.h>

#include "core/check.h"
#include "core/error.h"
#include "core/image_io.h"
#include "mb/version.h"

namespace mb {

std::string MapTypeName(MapType type) {
  switch (type) {
    case MapType::kLatLong:
      return "latlong";
    case MapType::kCube:
      return "cube";
    case MapType::kCubeHorizontalCross:
      return "cube_hcross";
    case MapType::kCubeVerticalCross:
      return "cube_vcross";
    case MapType::kAngular:
      return "angular";
    case MapType::kSphere:
      return "sphere";
  }
  MB_CHECK(false);  // not a MapType
  return {};
}

bool MapTypeFromName(const std::string& name, MapType* type) {
  for (MapType candidate : {MapType::kLatLong, MapType::kCube, MapType::kCubeHorizontalCross,
                            MapType::kCubeVerticalCross, MapType::kAngular, MapType::kSphere}) {
    if (name == MapTypeName(candidate)) {
      *type = candidate;
      return true;
    }
  }
  return false;
}

bool MapFileFormatFromName(const std::string& name, MapFileFormat* format) {
  if (name == "exr" || name == "exr-half" || name == "half") {
    *format = MapFileFormat::kExrHalf;
  } else if (name == "exr-float" || name == "float") {
    *format = MapFileFormat::kExrFloat;
  } else if (name == "hdr") {
    *format = MapFileFormat::kHdr;
  } else {
    return false;
  }
  return true;
}

std::string MapFileExtension(MapFileFormat format) {
  return format == MapFileFormat::kHdr ? ".hdr" : ".exr";
}

void WriteMap(const std::string& path, const Image& map, MapType type,
              const MapWriteOptions& options) {
  WriteOptions w;
  w.attributes = options.attributes;
  w.float_attributes = options.float_attributes;
  w.compression = options.compression;
  w.attributes["mirrorball:projection"] = MapTypeName(type);
  w.attributes["mirrorball:version"] = kVersion;
  if (type == MapType::kLatLong) w.envmap = EnvmapKind::kLatLong;
  // Only the N x 6N strip is an OpenEXR cube map (single faces are not).
  if (type == MapType::kCube && map.height == 6 * map.width) w.envmap = EnvmapKind::kCube;
  if (options.format == MapFileFormat::kHdr) {
    w.format = PixelFormat::kFloat;
    w.envmap = EnvmapKind::kNone;
    w.colour_only = true;  // Radiance HDR holds RGB only
    WriteImage(path, map, w);
    return;
  }
  w.format = options.format == MapFileFormat::kExrFloat ? PixelFormat::kFloat : PixelFormat::kHalf;
  w.channel_names = options.channel_names;
  w.float_channels = options.float_channels;
  if (w.channel_names.empty() && map.channels == 4) w.channel_names = {"R", "G", "B", "A"};
  WriteImage(path, map, w);
}

void WritePreview(const std::string& path, const Image& map, double exposure_stops) {
  WriteOptions w;
  w.format = PixelFormat::kUint8;
  w.exposure_stops = exposure_stops;
  w.colour_only = true;
  WriteImage(path, map, w);
}

MapHeader ReadMapHeader(const std::string& path) {
  auto in = OIIO::ImageInput::open(path);
  if (!in) throw InputError(path + ": cannot read the image header: " + OIIO::geterror());
  const OIIO::ImageSpec& spec = in->spec();
  MapHeader h;
  h.projection = std::string(spec.get_string_attribute("mirrorball:projection"));
  h.textureformat = std::string(spec.get_string_attribute("textureformat"));
  h.output_from_world = std::string(spec.get_string_attribute("mirrorball:output_from_world"));
  h.rim_band_deg = std::string(spec.get_string_attribute("mirrorball:rim_band_deg"));
  h.cube_face = std::string(spec.get_string_attribute("mirrorball:cube_face"));
  h.channel_names = spec.channelnames;
  in->close();
  return h;
}

}  // namespace mb
