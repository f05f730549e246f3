#pragma once
// Image files in and out, through OpenImageIO (JPEG, PNG, TIFF, EXR, HDR and
// whatever else the installed OIIO reads), keeping the EXIF a light probe
// needs.
//
// Reading: every file becomes an mb::Image of float pixels. 8- and 16-bit
// files are sRGB-encoded unless their metadata says linear; with
// `to_linear` they are decoded to linear values (in [0, 1]) and the image
// says kLinear. Float files (EXR, HDR, float TIFF) are linear radiance.
//
// Photos (ReadPhoto) are further normalised to what the pipeline expects:
// three linear colour channels with finite, non-negative values, and a mask
// of the pixels that hold no usable value (see PhotoRepair).
//
// Writing: to a temporary file in the destination folder, renamed over the
// destination only when complete (core/file_util.h: an interrupt or a failed
// write never leaves a truncated file; inside an OutputTransaction nothing is
// renamed before the whole job succeeds; an input is never overwritten). EXR
// outputs can carry the OpenEXR `envmap` attribute (through OIIO's
// "textureformat") and string attributes.

#include <cstdint>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "core/camera.h"
#include "core/image.h"

namespace mb {

// A rectangle of pixels: the top-left pixel and the size.
struct PixelWindow {
  int x = 0;
  int y = 0;
  int width = 0;
  int height = 0;
  bool operator==(const PixelWindow& o) const {
    return x == o.x && y == o.y && width == o.width && height == o.height;
  }
};

struct ImageMetadata {
  std::optional<double> exposure_time_s;
  // The file has an ExposureTime that is not a positive finite number (OIIO
  // 2.4 itself writes 1/16384 s and shorter as 1/0 into a JPEG's EXIF):
  // exposure_time_s is then unset. The text as read, for messages.
  std::string invalid_exposure_time;
  std::optional<double> f_number;
  std::optional<double> iso;
  std::optional<double> focal_length_mm;
  std::optional<double> focal_length_35mm;
  // The size of the picture the camera wrote, as EXIF records it
  // (PixelXDimension x PixelYDimension, of the stored image; a photo cropped
  // or resized later usually keeps them). Unset when absent or not positive.
  std::optional<int> exif_width, exif_height;
  // The sensor's pixels per mm along x at that size (EXIF
  // FocalPlaneXResolution in FocalPlaneResolutionUnit: inch when absent, as
  // EXIF says, cm, or mm), e.g. 3648 px / 7.44 mm = 490 for a Canon G11;
  // unset when absent or not positive.
  std::optional<double> focal_plane_px_per_mm;
  std::string camera_make;
  std::string camera_model;
  std::string file_format;                 // OIIO's format name, e.g. "jpeg", "openexr"
  int bits_per_sample = 0;                 // of the file, before conversion to float
  bool is_float_file = false;              // true for half/float pixel data
  std::string color_space;                 // as the file declared it, may be empty
  int channels = 0;                        // of the file
  std::vector<std::string> channel_names;  // of the file, e.g. "R", "G", "B", "A"
  int alpha_channel = -1;                  // index of the file's alpha channel, or -1
  // OpenEXR's windows, as the file gives them. Pixel coordinates are the
  // display window's: the readers return the display window, pixel (0, 0)
  // at its top-left, with the pixels of the data window (what the file
  // stores: a render region, an overscan) in their place; display pixels the
  // file does not store are 0 (LoadedImage::outside_data_window), stored
  // pixels beyond the display window are dropped. In the stored picture,
  // before the orientation below. Other formats: the two are equal.
  PixelWindow display_window;
  PixelWindow data_window;
  // The file's EXIF Orientation (1 to 8; 1 = as stored). The readers below
  // turn the pixels to show the picture as a viewer shows it, so that
  // pixel coordinates (hints, masks, the detected ball) are the ones a
  // person sees; sizes are the shown picture's.
  int orientation = 1;
  // The description of the file's embedded ICC profile ("sRGB IEC61966-2.1",
  // "Display P3", ...); empty without one. Pixels are always read as sRGB
  // primaries (IccProfileNote says when that is not what the file holds).
  std::string icc_profile;
  // The part of the camera's frame the picture shows, when its XMP says it
  // was cropped (crs:HasCrop, crs:CropLeft/Top/Right/Bottom/Angle, as
  // Lightroom and Camera Raw write them; read by Exiv2 from JPEG, TIFF and
  // PNG files, core/xmp.h); empty when not cropped or unknown.
  std::optional<FrameCrop> crop;
  // When the picture was taken, local time as "YYYY:MM:DD hh:mm:ss" (EXIF's
  // DateTimeOriginal, else DateTimeDigitized; not EXIF's DateTime, the time
  // the file was changed, nor an EXR's capDate, which OpenImageIO sets to
  // the time of writing), and the local time's offset east of UTC in seconds
  // when the file says it (+32400 for +09:00; an EXR's utcOffset). Empty /
  // unset when unknown. The maps carry it as OpenEXR's capDate and utcOffset.
  std::string capture_time;
  std::optional<double> capture_utc_offset_s;
};

// A date-time as EXIF ("2022:06:26 14:17:32"), XMP or ISO 8601
// ("2022-06-26T14:17:32.13+09:00") write it, as EXIF's "YYYY:MM:DD hh:mm:ss"
// in *local, and the offset east of UTC in seconds in *utc_offset_s when the
// text has one ("Z", "+hh:mm", "-hhmm"). Fractions of a second are dropped.
// False (outputs untouched) for anything else, including EXIF's blank
// "0000:00:00 00:00:00" and fields out of range.
bool ParseCaptureTime(const std::string& text, std::string* local,
                      std::optional<double>* utc_offset_s);

// The default pixel limit of every reader: above any single-shot camera (150
// MP) and a 16384 x 8192 lat-long (134 MP); reading needs 12 bytes per pixel
// for RGB floats, so the limit also bounds memory (2.4 GB).
inline constexpr double kDefaultMaxMegapixels = 200.0;

// How the values of an 8- or 16-bit file are encoded: as its metadata says
// (sRGB unless it says linear), or as the user says (`unwrap --response
// linear` for a linear TIFF from a raw converter, which often carries no
// colour-space tag). Float files are always linear.
enum class IntegerEncoding { kAsTagged, kLinear, kSrgb };

struct ReadOptions {
  // Decode sRGB-encoded integer files to linear values. Default true.
  bool to_linear = true;
  IntegerEncoding integer_encoding = IntegerEncoding::kAsTagged;
  // Refuse images whose declared size is above this many megapixels
  // (decompression bombs, mistakes), before any pixel is read. Default
  // kDefaultMaxMegapixels; must be > 0 (`--max-megapixels`).
  double max_megapixels = kDefaultMaxMegapixels;
};

// What ReadPhoto changed so that no bad value reaches a map. A masked pixel
// holds no data: its colour is set to 0 and it is marked in `invalid_mask`;
// maps give every direction that samples it alpha 0 (pipeline/). Negative
// values are clamped to 0 (radiance cannot be negative; small negative values
// are the noise of a black-level subtraction, so they are not masked).
struct PhotoRepair {
  std::int64_t nonfinite_pixels = 0;    // NaN or +-Inf in a colour channel: masked
  std::int64_t transparent_pixels = 0;  // alpha <= 0 (files with alpha): masked
  std::int64_t negative_values = 0;     // colour values < 0: clamped to 0
  // Pixels of the display window the file does not store (outside an
  // OpenEXR data window): masked.
  std::int64_t outside_data_window_pixels = 0;
  std::string channels_note;  // how the file's channels became RGB, if they were not RGB
  std::string window_note;    // stored pixels dropped beyond the display window, if any
  // 1 channel, 1 where masked, 0 elsewhere; empty when no pixel is masked.
  Image invalid_mask;

  std::int64_t masked_pixels() const {
    return nonfinite_pixels + transparent_pixels + outside_data_window_pixels;
  }
  // One line naming the file and what was repaired; empty if nothing was.
  std::string Summary(const std::string& path) const;
};

struct LoadedImage {
  Image image;
  ImageMetadata metadata;
  PhotoRepair repair;  // filled by ReadPhoto only
  // 1 channel, 1 at the pixels of the display window that the file does not
  // store (ImageMetadata::data_window; 0 in `image`), 0 elsewhere; empty when
  // the file stores them all.
  Image outside_data_window;
};

// Throws InputError naming the file and the problem (missing, unreadable,
// truncated, too large, no pixels). The pixels are read in bands, so a
// truncated file fails before memory for its whole declared size is used.
LoadedImage ReadImage(const std::string& path, const ReadOptions& options = {});

// A photo for the pipeline: ReadImage, then linear RGB (grey is replicated;
// an alpha channel is dropped after masking the transparent pixels; other
// extra channels are dropped; CMYK files are converted to RGB by
// OpenImageIO), finite and non-negative (RepairPhotoPixels); the pixels
// outside the data window are masked. Two colour channels (R, G) are neither
// grey nor RGB: InputError.
LoadedImage ReadPhoto(const std::string& path, const ReadOptions& options = {});

// Why a file with metadata `m` cannot be read as a photo's grey or RGB:
// two colour channels (R, G; U, V) are neither (taking one as grey would
// drop the other). Empty when it can. ReadPhoto and brackets refuse it.
std::string PhotoChannelsError(const std::string& path, const ImageMetadata& m);

// The repair step of ReadPhoto on an image already in memory (e.g. a merged
// bracket): non-finite colour values set to 0 and masked, negative ones
// clamped to 0. `alpha_channel` (or -1): pixels with alpha <= 0 are masked.
// The image keeps its channels.
PhotoRepair RepairPhotoPixels(Image* image, int alpha_channel = -1);

// The pixels of an 8- or 16-bit file as stored, without the conversion to
// float (a quarter of the memory of ReadImage for 8-bit files, and faster):
// interleaved, rows top to bottom, in `bytes` (8-bit) or `words` (16-bit;
// files of 9 to 16 bits are widened to 16 by OIIO). Throws InputError like
// ReadImage, and for float files.
struct IntegerPixels {
  int width = 0;
  int height = 0;
  int channels = 0;
  int bits = 8;                      // 8 or 16
  bool srgb_encoded = true;          // false when the file says it is linear
  std::vector<std::uint8_t> bytes;   // bits == 8
  std::vector<std::uint16_t> words;  // bits == 16
  ImageMetadata metadata;
  Image outside_data_window;  // as LoadedImage's
};
IntegerPixels ReadIntegerPixels(const std::string& path, const ReadOptions& options = {});

// The description in an ICC profile (its 'desc' tag, ICC v2 'desc' or v4
// 'mluc'), or "" if it has none or the bytes are not a profile.
std::string IccProfileDescription(const std::uint8_t* bytes, std::size_t size);
// Empty unless `m` has an ICC profile that is not sRGB (Display P3, Adobe
// RGB, ...): then a note for the user that its colours are read as sRGB's.
std::string IccProfileNote(const std::string& path, const ImageMetadata& m);

// Whether the readers take a file with metadata `m` as sRGB-encoded.
bool IsSrgbEncoded(const ImageMetadata& m, const ReadOptions& options);

// Only the header: size (the display window's, as the readers return it),
// channels, metadata. Throws InputError like ReadImage.
ImageMetadata ReadImageMetadata(const std::string& path, int* width, int* height, int* channels);

enum class EnvmapKind { kNone, kLatLong, kCube };
enum class PixelFormat { kHalf, kFloat, kUint8, kUint16 };

inline constexpr const char* kDefaultExrCompression = "piz";
// The largest half float: half EXRs clamp larger values to it.
inline constexpr float kHalfMax = 65504.0f;

struct WriteOptions {
  // Storage format; integer formats are written sRGB-encoded from linear data
  // (a preview), after multiplying by 2^exposure_stops. Default half.
  PixelFormat format = PixelFormat::kHalf;
  double exposure_stops = 0.0;
  EnvmapKind envmap = EnvmapKind::kNone;
  // Channel names; default R, G, B, A by count.
  std::vector<std::string> channel_names;
  // Extra string attributes for the header (EXR: string attributes).
  std::map<std::string, std::string> attributes;
  // Extra numeric attributes, e.g. "Exif:FocalLength" (a float) and
  // "Exif:FocalLengthIn35mmFilm" (an int in EXIF), which ReadImageMetadata
  // reads back.
  std::map<std::string, float> float_attributes;
  std::map<std::string, int> int_attributes;
  std::optional<double> exposure_time_s;  // written as ExposureTime
  // OpenEXR compression, one of ExrCompressionNames(); ignored by other
  // formats. PIZ (lossless wavelet) by default: it encodes a noisy half map
  // about 5 times faster than ZIP for a file a few per cent larger
  // (bench/bench_write.cc), and every OpenEXR reader has it.
  std::string compression = kDefaultExrCompression;
  // Channels (by name) stored as 32-bit float in a half file, whose values
  // can exceed the half range (a sampling density); OpenEXR only.
  std::vector<std::string> float_channels;
  // Write only the colour channels (the first 3, or 1 for grey): a preview
  // of a map with alpha or extra channels, without a copy of the image.
  bool colour_only = false;
};

// The OpenEXR compressions a file can be written with: the lossless ones
// (none, rle, zips, zip, piz) and the lossy ones (pxr24, b44, b44a, dwaa,
// dwab), as OpenEXR names them.
const std::vector<std::string>& ExrCompressionNames();
bool IsExrCompression(const std::string& name);
bool IsLossyExrCompression(const std::string& name);
// Empty if `name` is an OpenEXR compression, else a message naming `option`
// and the choices.
std::string ExrCompressionError(const std::string& option, const std::string& name);
// The help text of a --compression option.
inline constexpr const char* kExrCompressionHelp =
    "OpenEXR compression: piz (default), zip, zips, rle or none (lossless); pxr24, b44, b44a, "
    "dwaa or dwab (lossy)";

// Throws OutputError naming the file when it cannot be
// written; never leaves a partial file. Half-float files hold at most 65504:
// larger values are clamped to it (not written as infinity), NaN becomes 0.
void WriteImage(const std::string& path, const Image& image, const WriteOptions& options = {});

}  // namespace mb
