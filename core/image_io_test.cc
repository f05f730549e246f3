#include "core/image_io.h"

#include <cmath>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <optional>

#include <OpenEXR/ImfHeader.h>
#include <OpenEXR/ImfInputFile.h>
#include <OpenEXR/ImfStandardAttributes.h>
#include <OpenImageIO/imageio.h>
#include <gtest/gtest.h>

#include "core/error.h"
#include "tests/scratch_dir.h"

namespace mb {
namespace {

namespace fs = std::filesystem;

// Half floats carry 11 significant bits: relative error up to 2^-11.
constexpr double kHalfRelTol = 1.0 / 2048;
// 8-bit sRGB quantisation: half a code value at the steepest point of the
// curve is below 1/255 in linear units.
constexpr double kByteLinearTol = 1.0 / 255;

class ImageIoTest : public ::testing::Test {
 protected:
  void SetUp() override { dir_ = ::mb::testing::FreshTempDir("image_io"); }
  std::string Path(const std::string& name) const { return (dir_ / name).string(); }
  size_t FileCount() const {
    return static_cast<size_t>(std::distance(fs::directory_iterator(dir_), {}));
  }
  fs::path dir_;
};

Image Gradient(int w, int h, int c) {
  Image img(w, h, c);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x)
      for (int k = 0; k < c; ++k) img.at(x, y, k) = 0.01f * (x + 3 * y + 7 * k) + 0.001f;
  return img;
}

TEST_F(ImageIoTest, FloatExrRoundTripIsExact) {
  const Image img = Gradient(17, 9, 3);
  WriteOptions opt;
  opt.format = PixelFormat::kFloat;
  WriteImage(Path("a.exr"), img, opt);
  const LoadedImage back = ReadImage(Path("a.exr"));
  ASSERT_EQ(back.image.width, 17);
  ASSERT_EQ(back.image.channels, 3);
  EXPECT_EQ(back.image.encoding, Encoding::kLinear);
  EXPECT_EQ(back.image.pixels, img.pixels);
}

TEST_F(ImageIoTest, HalfExrKeepsElevenBits) {
  const Image img = Gradient(8, 8, 3);
  WriteImage(Path("h.exr"), img);
  const LoadedImage back = ReadImage(Path("h.exr"));
  for (size_t i = 0; i < img.pixels.size(); ++i) {
    EXPECT_NEAR(back.image.pixels[i], img.pixels[i], img.pixels[i] * kHalfRelTol);
  }
}

TEST_F(ImageIoTest, EnvmapAttributeIsTheRealOpenExrAttribute) {
  WriteOptions opt;
  opt.envmap = EnvmapKind::kLatLong;
  opt.attributes["mirrorball:note"] = "test";
  WriteImage(Path("ll.exr"), Gradient(16, 8, 3), opt);
  Imf::InputFile ll(Path("ll.exr").c_str());
  ASSERT_TRUE(Imf::hasEnvmap(ll.header()));
  EXPECT_EQ(Imf::envmap(ll.header()), Imf::ENVMAP_LATLONG);

  opt.envmap = EnvmapKind::kCube;
  WriteImage(Path("cube.exr"), Gradient(4, 24, 3), opt);
  Imf::InputFile cube(Path("cube.exr").c_str());
  ASSERT_TRUE(Imf::hasEnvmap(cube.header()));
  EXPECT_EQ(Imf::envmap(cube.header()), Imf::ENVMAP_CUBE);
}

TEST_F(ImageIoTest, PngPreviewIsSrgbAndDecodesBack) {
  Image img(4, 1, 3);
  const float values[4] = {0.0f, 0.05f, 0.2f, 0.8f};
  for (int x = 0; x < 4; ++x)
    for (int c = 0; c < 3; ++c) img.at(x, 0, c) = values[x];
  WriteOptions opt;
  opt.format = PixelFormat::kUint8;
  WriteImage(Path("p.png"), img, opt);
  const LoadedImage back = ReadImage(Path("p.png"));
  EXPECT_EQ(back.metadata.bits_per_sample, 8);
  for (int x = 0; x < 4; ++x) EXPECT_NEAR(back.image.at(x, 0, 1), values[x], kByteLinearTol);
  ReadOptions raw;
  raw.to_linear = false;
  const LoadedImage encoded = ReadImage(Path("p.png"), raw);
  EXPECT_EQ(encoded.image.encoding, Encoding::kSrgb);
  EXPECT_NEAR(encoded.image.at(3, 0, 0), LinearToSrgb(0.8f), 1.0 / 255);
}

TEST_F(ImageIoTest, ExrIsWrittenWithTheCompressionAsked) {
  const Image img = Gradient(40, 20, 4);
  WriteImage(Path("default.exr"), img);
  EXPECT_EQ(Imf::InputFile(Path("default.exr").c_str()).header().compression(),
            Imf::PIZ_COMPRESSION);
  const std::map<std::string, Imf::Compression> expected = {
      {"none", Imf::NO_COMPRESSION},   {"rle", Imf::RLE_COMPRESSION},
      {"zips", Imf::ZIPS_COMPRESSION}, {"zip", Imf::ZIP_COMPRESSION},
      {"piz", Imf::PIZ_COMPRESSION},   {"pxr24", Imf::PXR24_COMPRESSION},
      {"b44", Imf::B44_COMPRESSION},   {"b44a", Imf::B44A_COMPRESSION},
      {"dwaa", Imf::DWAA_COMPRESSION}, {"dwab", Imf::DWAB_COMPRESSION}};
  ASSERT_EQ(expected.size(), ExrCompressionNames().size());
  for (const std::string& name : ExrCompressionNames()) {
    WriteOptions opt;
    opt.compression = name;
    const std::string path = Path(name + ".exr");
    WriteImage(path, img, opt);
    EXPECT_EQ(Imf::InputFile(path.c_str()).header().compression(), expected.at(name)) << name;
    const LoadedImage back = ReadImage(path);
    ASSERT_EQ(back.image.channels, 4);
    if (IsLossyExrCompression(name)) continue;
    for (size_t i = 0; i < img.pixels.size(); ++i) {
      ASSERT_NEAR(back.image.pixels[i], img.pixels[i], img.pixels[i] * kHalfRelTol) << name;
    }
  }
  EXPECT_FALSE(IsExrCompression("zip9"));
  EXPECT_NE(ExrCompressionError("--compression", "zip9").find("--compression"), std::string::npos);
  EXPECT_EQ(ExrCompressionError("--compression", "zip"), "");
}

TEST_F(ImageIoTest, ColourOnlyWritesTheColourChannelsUnchanged) {
  const Image img = Gradient(9, 5, 4);
  WriteOptions opt;
  opt.format = PixelFormat::kFloat;
  opt.colour_only = true;
  WriteImage(Path("rgb.exr"), img, opt);
  opt.format = PixelFormat::kUint8;
  WriteImage(Path("rgb.png"), img, opt);
  WriteOptions full;
  full.format = PixelFormat::kUint8;
  const Image rgb = [&] {
    Image out(img.width, img.height, 3);
    for (int y = 0; y < img.height; ++y)
      for (int x = 0; x < img.width; ++x)
        for (int c = 0; c < 3; ++c) out.at(x, y, c) = img.at(x, y, c);
    return out;
  }();
  WriteImage(Path("rgb_copy.png"), rgb, full);
  const LoadedImage exr = ReadImage(Path("rgb.exr"));
  ASSERT_EQ(exr.image.channels, 3);
  EXPECT_EQ(exr.image.pixels, rgb.pixels);
  const LoadedImage png = ReadImage(Path("rgb.png"));
  ASSERT_EQ(png.image.channels, 3);
  EXPECT_EQ(png.image.pixels, ReadImage(Path("rgb_copy.png")).image.pixels);
}

TEST_F(ImageIoTest, PreviewCodesAreTheRoundedSrgbValues) {
  // Every code's step up, and the float just below it: the file holds
  // exactly the rounded sRGB value (the encoder is table-driven).
  const Srgb8Encoder& encoder = Srgb8Encoder::Get();
  Image img(255, 2, 1);
  for (int code = 1; code <= 255; ++code) {
    img.at(code - 1, 0) = encoder.StepUp(code);
    img.at(code - 1, 1) = std::nextafter(encoder.StepUp(code), 0.0f);
  }
  WriteOptions opt;
  opt.format = PixelFormat::kUint8;
  WriteImage(Path("codes.png"), img, opt);
  const IntegerPixels codes = ReadIntegerPixels(Path("codes.png"));
  ASSERT_EQ(codes.bytes.size(), 2u * 255u);
  for (int code = 1; code <= 255; ++code) {
    EXPECT_EQ(codes.bytes[code - 1], code);
    EXPECT_EQ(codes.bytes[255 + code - 1], code - 1);
  }
  // An infinite highlight is white, NaN black.
  Image special(2, 1, 1);
  special.at(0, 0) = std::numeric_limits<float>::infinity();
  special.at(1, 0) = std::numeric_limits<float>::quiet_NaN();
  WriteImage(Path("special.png"), special, opt);
  const IntegerPixels s = ReadIntegerPixels(Path("special.png"));
  EXPECT_EQ(s.bytes[0], 255);
  EXPECT_EQ(s.bytes[1], 0);
}

// Where the pixel shown at (x, y) is stored, for each EXIF Orientation: the
// TIFF/EXIF definitions ("row 0 is the visual top/bottom/left/right, column
// 0 the visual left/right/top/bottom"), for a W x H stored picture.
std::pair<int, int> StoredPixelShownAt(int orientation, int x, int y, int w, int h) {
  switch (orientation) {
    case 2:
      return {w - 1 - x, y};
    case 3:
      return {w - 1 - x, h - 1 - y};
    case 4:
      return {x, h - 1 - y};
    case 5:
      return {y, x};
    case 6:
      return {y, h - 1 - x};
    case 7:
      return {w - 1 - y, h - 1 - x};
    case 8:
      return {w - 1 - y, x};
    default:
      return {x, y};
  }
}

TEST_F(ImageIoTest, PicturesAreReadTurnedAsTheirExifOrientationShowsThem) {
  constexpr int kW = 5, kH = 3;
  Image stored(kW, kH, 3);
  for (int y = 0; y < kH; ++y)
    for (int x = 0; x < kW; ++x)
      for (int c = 0; c < 3; ++c) stored.at(x, y, c) = (1 + x + kW * y + 20 * c) / 100.0f;
  auto write = [&](int orientation) {
    WriteOptions opt;
    opt.format = PixelFormat::kUint16;
    opt.int_attributes["Orientation"] = orientation;
    const std::string path = Path("o" + std::to_string(orientation) + ".tif");
    WriteImage(path, stored, opt);
    return path;
  };
  // The same picture as stored, read back (Orientation 1): the reference.
  const LoadedImage as_stored = ReadImage(write(1));
  const IntegerPixels codes_stored = ReadIntegerPixels(Path("o1.tif"));
  ASSERT_EQ(as_stored.image.width, kW);
  for (int orientation = 1; orientation <= 8; ++orientation) {
    SCOPED_TRACE("Orientation " + std::to_string(orientation));
    const std::string path = write(orientation);
    const bool turned = orientation >= 5;
    const int w = turned ? kH : kW, h = turned ? kW : kH;

    int mw = 0, mh = 0, mc = 0;
    EXPECT_EQ(ReadImageMetadata(path, &mw, &mh, &mc).orientation, orientation);
    EXPECT_EQ(mw, w);
    EXPECT_EQ(mh, h);
    const LoadedImage shown = ReadImage(path);
    ASSERT_EQ(shown.image.width, w);
    ASSERT_EQ(shown.image.height, h);
    const IntegerPixels codes = ReadIntegerPixels(path);
    ASSERT_EQ(codes.width, w);
    ASSERT_EQ(codes.height, h);
    for (int y = 0; y < h; ++y)
      for (int x = 0; x < w; ++x) {
        const auto [sx, sy] = StoredPixelShownAt(orientation, x, y, kW, kH);
        for (int c = 0; c < 3; ++c) {
          EXPECT_EQ(shown.image.at(x, y, c), as_stored.image.at(sx, sy, c)) << x << "," << y;
          EXPECT_EQ(codes.words[(static_cast<size_t>(y) * w + x) * 3 + c],
                    codes_stored.words[(static_cast<size_t>(sy) * kW + sx) * 3 + c]);
        }
      }
  }
  // A phone's JPEG held sideways (Orientation 6) is read upright.
  WriteOptions jpeg;
  jpeg.format = PixelFormat::kUint8;
  jpeg.int_attributes["Orientation"] = 6;
  WriteImage(Path("phone.jpg"), Gradient(64, 32, 3), jpeg);
  const LoadedImage phone = ReadPhoto(Path("phone.jpg"));
  EXPECT_EQ(phone.image.width, 32);
  EXPECT_EQ(phone.image.height, 64);
  EXPECT_EQ(phone.metadata.orientation, 6);
}

// An XMP packet (APP1 segment after the SOI marker) around `description`,
// an rdf:Description, added to a JPEG.
void AddXmp(const std::string& path, const std::string& description) {
  std::ifstream in(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(in)), {});
  in.close();
  const std::string packet =
      "<?xpacket begin=\"\xEF\xBB\xBF\" id=\"W5M0MpCehiHzreSzNTczkc9d\"?>"
      "<x:xmpmeta xmlns:x=\"adobe:ns:meta/\"><rdf:RDF "
      "xmlns:rdf=\"http://www.w3.org/1999/02/22-rdf-syntax-ns#\">" +
      description + "</rdf:RDF></x:xmpmeta><?xpacket end=\"w\"?>";
  const std::string payload = std::string("http://ns.adobe.com/xap/1.0/") + '\0' + packet;
  const size_t length = payload.size() + 2;
  std::string segment = "\xFF\xE1";
  segment += static_cast<char>(length >> 8);
  segment += static_cast<char>(length & 0xFF);
  segment += payload;
  ASSERT_EQ(bytes.substr(0, 2), "\xFF\xD8");
  bytes.insert(2, segment);
  std::ofstream(path, std::ios::binary) << bytes;
}

constexpr const char* kCrsDescription =
    "<rdf:Description rdf:about=\"\" "
    "xmlns:crs=\"http://ns.adobe.com/camera-raw-settings/1.0/\" ";

// A JPEG as Lightroom exports a crop: the crs:Crop* settings of the camera
// frame it shows, as attributes of an rdf:Description.
void AddCropXmp(const std::string& path, const std::string& crop_attributes) {
  AddXmp(path, kCrsDescription + crop_attributes + "></rdf:Description>");
}

TEST_F(ImageIoTest, ACropOfTheCameraFrameIsReadFromTheXmp) {
  WriteOptions jpeg;
  jpeg.format = PixelFormat::kUint8;
  const std::string path = Path("crop.jpg");
  WriteImage(path, Gradient(40, 30, 3), jpeg);
  AddCropXmp(path,
             "crs:CropTop=\"0\" crs:CropLeft=\"0.171463\" crs:CropBottom=\"1\" "
             "crs:CropRight=\"0.923495\" crs:CropAngle=\"0\" crs:HasCrop=\"True\"");
  const LoadedImage cropped = ReadPhoto(path);
  ASSERT_TRUE(cropped.metadata.crop.has_value());
  EXPECT_NEAR(cropped.metadata.crop->left, 0.171463, 1e-6);
  EXPECT_NEAR(cropped.metadata.crop->right, 0.923495, 1e-6);
  EXPECT_EQ(cropped.metadata.crop->top, 0.0);
  EXPECT_EQ(cropped.metadata.crop->bottom, 1.0);
  EXPECT_EQ(cropped.image.width, 40);  // the pixels are the photo's, as always

  // Settings without a crop, or a crop of the whole frame, are no crop.
  for (const std::string& attributes :
       {std::string("crs:CropLeft=\"0.2\" crs:CropRight=\"0.9\" crs:CropTop=\"0\" "
                    "crs:CropBottom=\"1\" crs:HasCrop=\"False\""),
        std::string("crs:CropLeft=\"0\" crs:CropRight=\"1\" crs:CropTop=\"0\" "
                    "crs:CropBottom=\"1\" crs:HasCrop=\"True\"")}) {
    const std::string other = Path("other.jpg");
    WriteImage(other, Gradient(40, 30, 3), jpeg);
    AddCropXmp(other, attributes);
    EXPECT_FALSE(ReadPhoto(other).metadata.crop.has_value()) << attributes;
  }
}

// RDF allows a property as an attribute of rdf:Description (empty, as
// Lightroom writes it, or not) or as an element: each gives the same crop,
// and so does the bundled Lightroom export samples/photos/tokyo.jpg.
TEST_F(ImageIoTest, TheXmpCropIsTheSameInEveryRdfSerialisation) {
  const std::string attributes =
      "crs:CropTop=\"0.1\" crs:CropLeft=\"0.171463\" crs:CropBottom=\"0.9\" "
      "crs:CropRight=\"0.923495\" crs:CropAngle=\"0\" crs:HasCrop=\"True\"";
  const std::string elements =
      "<crs:CropTop>0.1</crs:CropTop><crs:CropLeft>0.171463</crs:CropLeft>"
      "<crs:CropBottom>0.9</crs:CropBottom><crs:CropRight>0.923495</crs:CropRight>"
      "<crs:CropAngle>0</crs:CropAngle><crs:HasCrop>True</crs:HasCrop>";
  const std::map<std::string, std::string> forms = {
      {"attributes, empty element", kCrsDescription + attributes + "/>"},
      {"attributes", kCrsDescription + attributes + "></rdf:Description>"},
      {"elements", kCrsDescription + std::string(">") + elements + "</rdf:Description>"}};
  WriteOptions jpeg;
  jpeg.format = PixelFormat::kUint8;
  for (const auto& [form, description] : forms) {
    const std::string path = Path("crop.jpg");
    WriteImage(path, Gradient(40, 30, 3), jpeg);
    AddXmp(path, description);
    const std::optional<FrameCrop> crop = ReadPhoto(path).metadata.crop;
    ASSERT_TRUE(crop.has_value()) << form;
    EXPECT_NEAR(crop->left, 0.171463, 1e-9) << form;
    EXPECT_NEAR(crop->right, 0.923495, 1e-9) << form;
    EXPECT_NEAR(crop->top, 0.1, 1e-9) << form;
    EXPECT_NEAR(crop->bottom, 0.9, 1e-9) << form;
    EXPECT_EQ(crop->angle_deg, 0.0) << form;
  }
  int w = 0, h = 0, c = 0;
  const ImageMetadata tokyo =
      ReadImageMetadata(std::string(MB_SOURCE_DIR) + "/samples/photos/tokyo.jpg", &w, &h, &c);
  ASSERT_TRUE(tokyo.crop.has_value());
  EXPECT_NEAR(tokyo.crop->left, 0.171463, 1e-9);
  EXPECT_NEAR(tokyo.crop->right, 0.923495, 1e-9);
  EXPECT_EQ(tokyo.crop->top, 0.0);
  EXPECT_EQ(tokyo.crop->bottom, 1.0);
}

// A minimal ICC profile: the 128-byte header ('acsp' at 36), one tag entry
// ('desc'), and the tag: v2 'desc' (ASCII) or v4 'mluc' (UTF-16BE).
std::vector<std::uint8_t> IccProfile(const std::string& description, bool v4) {
  std::vector<std::uint8_t> p(144, 0);
  auto put32 = [&](size_t at, std::uint32_t v) {
    if (p.size() < at + 4) p.resize(at + 4, 0);
    for (int k = 0; k < 4; ++k) p[at + k] = static_cast<std::uint8_t>(v >> (24 - 8 * k));
  };
  auto put = [&](size_t at, const std::string& text) {
    if (p.size() < at + text.size()) p.resize(at + text.size(), 0);
    for (size_t k = 0; k < text.size(); ++k) p[at + k] = static_cast<std::uint8_t>(text[k]);
  };
  put(36, "acsp");
  put32(128, 1);
  put(132, "desc");
  put32(136, 144);  // offset of the tag
  std::vector<std::uint8_t> tag;
  if (v4) {
    put(144, "mluc");
    put32(152, 1);   // records
    put32(156, 12);  // record size
    put(160, "enUS");
    put32(164, static_cast<std::uint32_t>(2 * description.size()));
    put32(168, 28);  // the string's offset in the tag
    for (size_t k = 0; k < description.size(); ++k) {
      put(144 + 28 + 2 * k, std::string(1, '\0') + description[k]);
    }
  } else {
    put(144, "desc");
    put32(152, static_cast<std::uint32_t>(description.size() + 1));
    put(156, description);
    p.push_back(0);
  }
  put32(140, static_cast<std::uint32_t>(p.size() - 144));  // the tag's size
  return p;
}

TEST_F(ImageIoTest, AnIccProfileThatIsNotSrgbIsNoted) {
  for (bool v4 : {false, true}) {
    const std::vector<std::uint8_t> p3 = IccProfile("Display P3", v4);
    EXPECT_EQ(IccProfileDescription(p3.data(), p3.size()), "Display P3") << v4;
    const std::vector<std::uint8_t> srgb = IccProfile("sRGB IEC61966-2.1", v4);
    EXPECT_EQ(IccProfileDescription(srgb.data(), srgb.size()), "sRGB IEC61966-2.1") << v4;
    // Truncated or not a profile: no description, no crash.
    for (size_t n = 0; n < p3.size(); ++n) {
      EXPECT_EQ(IccProfileDescription(p3.data(), n), "") << n;
    }
  }
  ImageMetadata m;
  EXPECT_EQ(IccProfileNote("a.jpg", m), "");
  m.icc_profile = "sRGB IEC61966-2.1";
  EXPECT_EQ(IccProfileNote("a.jpg", m), "");
  m.icc_profile = "Display P3";
  const std::string note = IccProfileNote("a.jpg", m);
  EXPECT_NE(note.find("a.jpg"), std::string::npos) << note;
  EXPECT_NE(note.find("Display P3"), std::string::npos) << note;
}

TEST(CaptureTime, ExifXmpAndIsoFormsParseToExifsLocalTimeAndTheOffset) {
  struct Case {
    const char* text;
    const char* local;  // nullptr: refused
    std::optional<double> offset_s;
  };
  const Case cases[] = {
      {"2022:06:26 14:17:32", "2022:06:26 14:17:32", std::nullopt},
      {"2022:06:26 14:17:32.131551+09:00", "2022:06:26 14:17:32", 32400.0},
      {"2022-06-26T14:17:30.407013824+09:00", "2022:06:26 14:17:30", 32400.0},
      {"2022-06-26T14:17:30Z", "2022:06:26 14:17:30", 0.0},
      {"1999:12:31 23:59:60-0330", "1999:12:31 23:59:60", -12600.0},
      {"2022:06:26 14:17:32 ", "2022:06:26 14:17:32", std::nullopt},  // padded
      {"0000:00:00 00:00:00", nullptr, std::nullopt},                 // EXIF's blank
      {"    :  :     :  :  ", nullptr, std::nullopt},
      {"2022:13:26 14:17:32", nullptr, std::nullopt},
      {"2022:06:26 24:17:32", nullptr, std::nullopt},
      {"2022:06:26", nullptr, std::nullopt},
      {"2022:06-26 14:17:32", nullptr, std::nullopt},
      {"2022:06:26 14:17:32+9", nullptr, std::nullopt},
      {"2022:06:26 14:17:32+15:00", nullptr, std::nullopt},
      {"2022:06:26 14:17:32.", nullptr, std::nullopt},
      {"2022:06:26 14:17:32 PM", nullptr, std::nullopt},
  };
  for (const Case& c : cases) {
    std::string local = "untouched";
    std::optional<double> offset = -1.0;
    const bool ok = ParseCaptureTime(c.text, &local, &offset);
    EXPECT_EQ(ok, c.local != nullptr) << c.text;
    if (!c.local) {
      EXPECT_EQ(local, "untouched") << c.text;
      EXPECT_EQ(offset, -1.0) << c.text;
      continue;
    }
    EXPECT_EQ(local, c.local) << c.text;
    EXPECT_EQ(offset, c.offset_s) << c.text;
  }
}

// A JPEG's EXIF DateTimeOriginal is its capture time; its DateTime (when the
// file was last changed) is not. An EXR's Exif:DateTimeOriginal and
// utcOffset are; its capDate alone is not (OIIO puts the time of writing
// there).
TEST_F(ImageIoTest, CaptureTimeIsReadFromExifDateTimeOriginal) {
  WriteOptions jpeg;
  jpeg.format = PixelFormat::kUint8;
  jpeg.attributes["Exif:DateTimeOriginal"] = "2021:03:04 05:06:07";
  jpeg.attributes["DateTime"] = "2023:01:01 00:00:00";
  WriteImage(Path("taken.jpg"), Gradient(8, 8, 3), jpeg);
  const ImageMetadata taken = ReadImage(Path("taken.jpg")).metadata;
  EXPECT_EQ(taken.capture_time, "2021:03:04 05:06:07");
  EXPECT_FALSE(taken.capture_utc_offset_s.has_value());

  WriteOptions edited = jpeg;
  edited.attributes.erase("Exif:DateTimeOriginal");
  WriteImage(Path("edited.jpg"), Gradient(8, 8, 3), edited);
  EXPECT_EQ(ReadImage(Path("edited.jpg")).metadata.capture_time, "");

  WriteOptions exr;
  exr.format = PixelFormat::kHalf;
  exr.attributes["Exif:DateTimeOriginal"] = "2021:03:04 05:06:07";
  exr.float_attributes["utcOffset"] = 3600.0f;  // UTC - local: one hour west
  WriteImage(Path("dated.exr"), Gradient(4, 4, 3), exr);
  const ImageMetadata from_exr = ReadImage(Path("dated.exr")).metadata;
  EXPECT_EQ(from_exr.capture_time, "2021:03:04 05:06:07");
  ASSERT_TRUE(from_exr.capture_utc_offset_s.has_value());
  EXPECT_EQ(*from_exr.capture_utc_offset_s, -3600.0);

  WriteOptions undated;
  undated.format = PixelFormat::kHalf;
  undated.attributes["DateTime"] = "2021:03:04 05:06:07";  // capDate only
  WriteImage(Path("undated.exr"), Gradient(4, 4, 3), undated);
  {
    Imf::InputFile file(Path("undated.exr").c_str());
    ASSERT_TRUE(Imf::hasCapDate(file.header()));
    EXPECT_EQ(Imf::capDate(file.header()), "2021:03:04 05:06:07");
  }
  EXPECT_EQ(ReadImage(Path("undated.exr")).metadata.capture_time, "");
}

TEST_F(ImageIoTest, MissingEmptyAndTruncatedFilesNameTheFile) {
  auto expect_error = [](const std::string& path, const std::string& what) {
    try {
      ReadImage(path);
      ADD_FAILURE() << "no error for " << path;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(path), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find(what), std::string::npos) << e.what();
      EXPECT_EQ(e.exit_status(), kExitUsage);
    }
  };
  expect_error(Path("missing.exr"), "no such file");
  std::ofstream(Path("empty.png")).close();
  expect_error(Path("empty.png"), "empty");
  std::ofstream(Path("text.jpg")) << "this is not a picture\n";
  expect_error(Path("text.jpg"), "cannot read");
  // A truncated EXR: the first half of a valid file.
  WriteImage(Path("whole.exr"), Gradient(64, 64, 3));
  std::ifstream whole(Path("whole.exr"), std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(whole)), {});
  std::ofstream(Path("cut.exr"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  try {
    ReadImage(Path("cut.exr"));
    ADD_FAILURE() << "no error for a truncated file";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.exr"), std::string::npos);
  }
}

// A PNG cut anywhere after its header is refused from its chunk list,
// before the decoder runs (core/image_io.cc, PngChunkError), and a PNG
// whose last byte is missing too; the whole file still reads.
TEST_F(ImageIoTest, TruncatedPngIsRefusedAtEveryLength) {
  WriteOptions opt;
  opt.format = PixelFormat::kUint8;
  WriteImage(Path("whole.png"), Gradient(40, 30, 3), opt);
  std::ifstream whole(Path("whole.png"), std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(whole)), {});
  ASSERT_GT(bytes.size(), 100u);
  EXPECT_EQ(ReadImage(Path("whole.png")).image.width, 40);
  // From just after the signature and IHDR (33 bytes) to one byte short.
  for (size_t n :
       {size_t{40}, bytes.size() / 3, bytes.size() / 2, bytes.size() - 12, bytes.size() - 1}) {
    const std::string cut = Path("cut" + std::to_string(n) + ".png");
    std::ofstream(cut, std::ios::binary) << bytes.substr(0, n);
    try {
      ReadImage(cut);
      ADD_FAILURE() << "no error for " << n << " of " << bytes.size() << " bytes";
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(cut), std::string::npos) << e.what();
      EXPECT_NE(std::string(e.what()).find("damaged or truncated"), std::string::npos) << e.what();
    }
  }
}

// The stored codes of 8- and 16-bit files, exactly as ReadImage sees them
// (before its conversion to float); float files and damaged files refused.
TEST_F(ImageIoTest, ReadIntegerPixelsGivesTheStoredCodes) {
  ReadOptions raw;
  raw.to_linear = false;
  for (PixelFormat format : {PixelFormat::kUint8, PixelFormat::kUint16}) {
    const bool wide = format == PixelFormat::kUint16;
    const std::string path = Path(wide ? "g16.png" : "g8.png");
    WriteOptions o;
    o.format = format;
    WriteImage(path, Gradient(37, 150, 3), o);  // more rows than one band
    const IntegerPixels px = ReadIntegerPixels(path);
    const Image f = ReadImage(path, raw).image;
    ASSERT_EQ(px.width, 37);
    ASSERT_EQ(px.height, 150);
    ASSERT_EQ(px.channels, 3);
    EXPECT_EQ(px.bits, wide ? 16 : 8);
    EXPECT_TRUE(px.srgb_encoded);
    ASSERT_EQ((wide ? px.words.size() : px.bytes.size()), f.pixels.size());
    const double top = wide ? 65535.0 : 255.0;
    for (size_t i = 0; i < f.pixels.size(); ++i) {
      const double code = wide ? px.words[i] : px.bytes[i];
      ASSERT_EQ(code, std::round(f.pixels[i] * top)) << i;
    }
  }
  WriteImage(Path("f.exr"), Gradient(8, 8, 3));
  EXPECT_THROW(ReadIntegerPixels(Path("f.exr")), InputError);
  std::ifstream whole(Path("g8.png"), std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(whole)), {});
  std::ofstream(Path("cut.png"), std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  try {
    ReadIntegerPixels(Path("cut.png"));
    ADD_FAILURE() << "no error for a truncated file";
  } catch (const InputError& e) {
    EXPECT_NE(std::string(e.what()).find("cut.png"), std::string::npos) << e.what();
    EXPECT_EQ(e.exit_status(), kExitUsage);
  }
  ReadOptions small;
  small.max_megapixels = 0.001;
  EXPECT_THROW(ReadIntegerPixels(Path("g8.png"), small), InputError);
}

TEST_F(ImageIoTest, PixelLimitIsEnforcedBeforeReading) {
  WriteImage(Path("big.exr"), Gradient(200, 100, 3));
  ReadOptions opt;
  opt.max_megapixels = 0.01;
  EXPECT_THROW(ReadImage(Path("big.exr"), opt), InputError);
}

TEST_F(ImageIoTest, FailedWriteLeavesNothingBehind) {
  EXPECT_THROW(WriteImage(Path("no/such/folder/x.exr"), Gradient(4, 4, 3)), OutputError);
  EXPECT_THROW(WriteImage(Path("x.unknownext"), Gradient(4, 4, 3)), OutputError);
  EXPECT_EQ(FileCount(), 0u);
  WriteImage(Path("ok.exr"), Gradient(4, 4, 3));
  EXPECT_EQ(FileCount(), 1u);  // no temporary left next to it
}

TEST_F(ImageIoTest, ExposureTimeRoundTrips) {
  WriteOptions opt;
  opt.exposure_time_s = 1.0 / 125;
  WriteImage(Path("e.exr"), Gradient(4, 4, 3), opt);
  const LoadedImage back = ReadImage(Path("e.exr"));
  ASSERT_TRUE(back.metadata.exposure_time_s.has_value());
  EXPECT_NEAR(*back.metadata.exposure_time_s, 1.0 / 125, 1e-7);
}

// JPEG EXIF stores a rational: short brackets (1 / 2^k s, which OIIO 2.4
// alone writes as 1/0) and times that are not 1 / n come back to float
// precision.
TEST_F(ImageIoTest, JpegExposureTimeRoundTripsAsAnExactRational) {
  for (const double t : {1.0 / 16384, 1.0 / 8000, 1e-4, 0.3, 1.0 / 3, 2.5, 30.0}) {
    WriteOptions opt;
    opt.format = PixelFormat::kUint8;
    opt.exposure_time_s = t;
    WriteImage(Path("e.jpg"), Gradient(8, 8, 3), opt);
    const LoadedImage back = ReadImage(Path("e.jpg"));
    ASSERT_TRUE(back.metadata.exposure_time_s.has_value()) << t;
    EXPECT_NEAR(*back.metadata.exposure_time_s, t, 1e-6 * t);
  }
}

// The tags that say whether a focal length applies to this picture
// (calibrate/calibration.h CheckExifFocal): the camera's picture size and the
// focal plane resolution, whose unit is inch unless the file says cm or mm.
TEST_F(ImageIoTest, JpegPictureSizeAndFocalPlaneResolutionAreRead) {
  WriteOptions opt;
  opt.format = PixelFormat::kUint8;
  opt.int_attributes["Exif:PixelXDimension"] = 3648;
  opt.int_attributes["Exif:PixelYDimension"] = 2736;
  opt.float_attributes["Exif:FocalPlaneXResolution"] = 12453.0f;  // px per inch
  opt.float_attributes["Exif:FocalLength"] = 6.1f;
  WriteImage(Path("g11.jpg"), Gradient(8, 6, 3), opt);
  int w = 0, h = 0, c = 0;
  ImageMetadata m = ReadImageMetadata(Path("g11.jpg"), &w, &h, &c);
  ASSERT_TRUE(m.exif_width && m.exif_height);
  EXPECT_EQ(*m.exif_width, 3648);
  EXPECT_EQ(*m.exif_height, 2736);
  ASSERT_TRUE(m.focal_plane_px_per_mm);
  EXPECT_NEAR(*m.focal_plane_px_per_mm, 12453.0 / 25.4, 1e-3);
  opt.int_attributes["Exif:FocalPlaneResolutionUnit"] = 3;  // cm
  WriteImage(Path("cm.jpg"), Gradient(8, 6, 3), opt);
  m = ReadImageMetadata(Path("cm.jpg"), &w, &h, &c);
  ASSERT_TRUE(m.focal_plane_px_per_mm);
  EXPECT_NEAR(*m.focal_plane_px_per_mm, 1245.3, 1e-3);
  // Absent: unset.
  WriteImage(Path("none.jpg"), Gradient(8, 6, 3), WriteOptions{PixelFormat::kUint8});
  m = ReadImageMetadata(Path("none.jpg"), &w, &h, &c);
  EXPECT_FALSE(m.focal_plane_px_per_mm.has_value());
}

TEST_F(ImageIoTest, EveryWritableFormatReadsBack) {
  // Each format goes through a different writer path (in memory, or a
  // temporary file for TIFF): each file must read back with its pixels.
  const Image img = Gradient(9, 7, 3);
  for (const char* name : {"a.exr", "a.hdr", "a.png", "a.jpg", "a.tif"}) {
    WriteOptions opt;
    const bool integer = std::string(name).find(".exr") == std::string::npos &&
                         std::string(name).find(".hdr") == std::string::npos;
    opt.format = integer ? PixelFormat::kUint8 : PixelFormat::kFloat;
    WriteImage(Path(name), img, opt);
    const LoadedImage back = ReadImage(Path(name));
    ASSERT_EQ(back.image.width, 9) << name;
    ASSERT_EQ(back.image.height, 7) << name;
    // Radiance HDR keeps 8-bit mantissas; JPEG is lossy: only a coarse check.
    const double tol = std::string(name) == "a.jpg" ? 0.05 : 0.01;
    EXPECT_NEAR(back.image.at(8, 6, 1), img.at(8, 6, 1), tol * 8) << name;
  }
}

TEST_F(ImageIoTest, HalfFilesClampInsteadOfStoringInfinity) {
  Image img = Gradient(4, 4, 3);
  img.at(0, 0, 0) = 1e6f;  // a sun brighter than half floats hold
  img.at(1, 0, 0) = NAN;
  WriteImage(Path("h.exr"), img);
  const LoadedImage back = ReadImage(Path("h.exr"));
  EXPECT_EQ(back.image.at(0, 0, 0), 65504.0f);
  EXPECT_EQ(back.image.at(1, 0, 0), 0.0f);
  for (float v : back.image.pixels) EXPECT_TRUE(std::isfinite(v));
}

TEST_F(ImageIoTest, ReadPhotoMasksNonFiniteAndClampsNegativeValues) {
  Image img = Gradient(5, 4, 3);
  img.at(1, 1, 0) = NAN;
  img.at(2, 1, 2) = INFINITY;
  img.at(3, 3, 1) = -0.5f;
  WriteOptions opt;
  opt.format = PixelFormat::kFloat;
  WriteImage(Path("p.exr"), img, opt);
  const LoadedImage photo = ReadPhoto(Path("p.exr"));
  EXPECT_EQ(photo.repair.nonfinite_pixels, 2);
  EXPECT_EQ(photo.repair.negative_values, 1);
  ASSERT_FALSE(photo.repair.invalid_mask.empty());
  for (int y = 0; y < 4; ++y) {
    for (int x = 0; x < 5; ++x) {
      const bool bad = (x == 1 && y == 1) || (x == 2 && y == 1);
      EXPECT_EQ(photo.repair.invalid_mask.at(x, y), bad ? 1.0f : 0.0f) << x << "," << y;
      for (int c = 0; c < 3; ++c) {
        const float v = photo.image.at(x, y, c);
        EXPECT_TRUE(std::isfinite(v) && v >= 0.0f);
        if (bad) {
          EXPECT_EQ(v, 0.0f);
        }
      }
    }
  }
  EXPECT_EQ(photo.image.at(3, 3, 1), 0.0f);
  EXPECT_EQ(photo.image.at(4, 3, 2), img.at(4, 3, 2));  // good values untouched
  const std::string summary = photo.repair.Summary("p.exr");
  EXPECT_NE(summary.find("p.exr: 2 pixels are NaN or infinite: masked"), std::string::npos)
      << summary;
  EXPECT_NE(summary.find("1 negative values clamped"), std::string::npos) << summary;
}

// 8- and 16-bit files are decoded through a table of every code value: the
// same floats, bit for bit, as OIIO's own conversion to float followed by
// the sRGB decoding of each colour value (alpha left linear), on more rows
// than one read band.
TEST_F(ImageIoTest, IntegerFilesDecodeExactlyAsFloatReadsDo) {
  for (PixelFormat format : {PixelFormat::kUint8, PixelFormat::kUint16}) {
    for (int channels : {3, 4}) {
      const std::string path = Path(std::string(format == PixelFormat::kUint8 ? "b" : "w") +
                                    std::to_string(channels) + ".png");
      WriteOptions o;
      o.format = format;
      if (channels == 4) o.channel_names = {"R", "G", "B", "A"};
      WriteImage(path, Gradient(41, 150, channels), o);
      auto in = OIIO::ImageInput::open(path);
      ASSERT_TRUE(in) << path;
      const OIIO::ImageSpec& spec = in->spec();
      ASSERT_EQ(spec.nchannels, channels);
      std::vector<float> expected(static_cast<size_t>(spec.width) * spec.height * channels);
      ASSERT_TRUE(in->read_image(0, 0, 0, channels, OIIO::TypeDesc::FLOAT, expected.data()));
      const int alpha = spec.alpha_channel;
      in->close();
      const Image linear = ReadImage(path).image;
      EXPECT_EQ(linear.encoding, Encoding::kLinear);
      ReadOptions raw;
      raw.to_linear = false;
      const Image encoded = ReadImage(path, raw).image;
      ASSERT_EQ(linear.pixels.size(), expected.size());
      ASSERT_EQ(encoded.pixels.size(), expected.size());
      for (size_t i = 0; i < expected.size(); ++i) {
        const bool is_alpha = static_cast<int>(i % channels) == alpha;
        ASSERT_EQ(encoded.pixels[i], expected[i]) << path << " value " << i;
        ASSERT_EQ(linear.pixels[i], is_alpha ? expected[i] : SrgbToLinear(expected[i]))
            << path << " value " << i;
      }
    }
  }
}

TEST_F(ImageIoTest, ReadPhotoGivesRgbFromGreyAndRgba) {
  Image grey(3, 2, 1);
  grey.at(2, 1) = 0.5f;
  WriteOptions opt;
  opt.format = PixelFormat::kFloat;
  WriteImage(Path("grey.exr"), grey, opt);
  const LoadedImage g = ReadPhoto(Path("grey.exr"));
  ASSERT_EQ(g.image.channels, 3);
  for (int c = 0; c < 3; ++c) EXPECT_EQ(g.image.at(2, 1, c), 0.5f);
  EXPECT_TRUE(g.repair.invalid_mask.empty());

  Image rgba(3, 2, 4);
  for (int c = 0; c < 4; ++c) rgba.at(1, 0, c) = 0.25f * (c + 1);
  rgba.at(0, 0, 3) = 1.0f;
  rgba.at(2, 1, 3) = 1.0f;  // every other pixel transparent
  opt.channel_names = {"R", "G", "B", "A"};
  WriteImage(Path("rgba.exr"), rgba, opt);
  const LoadedImage p = ReadPhoto(Path("rgba.exr"));
  ASSERT_EQ(p.image.channels, 3);
  EXPECT_EQ(p.image.at(1, 0, 2), 0.75f);
  EXPECT_EQ(p.repair.transparent_pixels, 3);
  EXPECT_EQ(p.repair.invalid_mask.at(0, 1), 1.0f);
  EXPECT_EQ(p.repair.invalid_mask.at(1, 0), 0.0f);
}

// An EXR (float RGB) whose data window is `data` and display window
// `display`, written by OIIO; pixel (x, y) of the data window (file
// coordinates) holds (x, y, 1) + 1000.
void WriteWindowedExr(const std::string& path, const PixelWindow& data,
                      const PixelWindow& display) {
  OIIO::ImageSpec spec(data.width, data.height, 3, OIIO::TypeDesc::FLOAT);
  spec.x = data.x;
  spec.y = data.y;
  spec.full_x = display.x;
  spec.full_y = display.y;
  spec.full_width = display.width;
  spec.full_height = display.height;
  std::vector<float> pixels;
  for (int y = data.y; y < data.y + data.height; ++y) {
    for (int x = data.x; x < data.x + data.width; ++x) {
      for (float v : {x + 1000.0f, y + 1000.0f, 1001.0f}) pixels.push_back(v);
    }
  }
  auto out = OIIO::ImageOutput::create(path);
  ASSERT_TRUE(out);
  ASSERT_TRUE(out->open(path, spec));
  ASSERT_TRUE(out->write_image(OIIO::TypeDesc::FLOAT, pixels.data()));
  ASSERT_TRUE(out->close());
}

// OpenEXR pixel coordinates are the display window's: a render region (a
// data window inside it) is placed where it belongs, and the pixels it
// does not store are masked; a data window beyond it (an overscan) is cut
// to it. Both relative to the display window's own origin.
TEST_F(ImageIoTest, ExrPixelsArePlacedInTheDisplayWindow) {
  const PixelWindow display{100, 50, 40, 30};
  const std::string region = Path("region.exr");
  WriteWindowedExr(region, {110, 55, 20, 15}, display);
  int w = 0, h = 0, c = 0;
  ReadImageMetadata(region, &w, &h, &c);
  EXPECT_EQ(w, 40);
  EXPECT_EQ(h, 30);
  const LoadedImage photo = ReadPhoto(region);
  ASSERT_EQ(photo.image.width, 40);
  ASSERT_EQ(photo.image.height, 30);
  EXPECT_EQ(photo.metadata.display_window, display);
  EXPECT_EQ(photo.metadata.data_window, (PixelWindow{110, 55, 20, 15}));
  ASSERT_FALSE(photo.repair.invalid_mask.empty());
  EXPECT_EQ(photo.repair.outside_data_window_pixels, 40 * 30 - 20 * 15);
  EXPECT_EQ(photo.repair.masked_pixels(), 40 * 30 - 20 * 15);
  for (int y = 0; y < 30; ++y) {
    for (int x = 0; x < 40; ++x) {
      const bool stored = x >= 10 && x < 30 && y >= 5 && y < 20;
      ASSERT_EQ(photo.repair.invalid_mask.at(x, y), stored ? 0.0f : 1.0f) << x << "," << y;
      ASSERT_EQ(photo.image.at(x, y, 0), stored ? 1100.0f + x : 0.0f) << x << "," << y;
      ASSERT_EQ(photo.image.at(x, y, 1), stored ? 1050.0f + y : 0.0f) << x << "," << y;
    }
  }
  const std::string summary = photo.repair.Summary("region.exr");
  EXPECT_NE(summary.find("900 pixels of the display window are outside the data window"),
            std::string::npos)
      << summary;

  const std::string overscan = Path("overscan.exr");
  WriteWindowedExr(overscan, {90, 45, 60, 40}, display);
  const LoadedImage wide = ReadPhoto(overscan);
  ASSERT_EQ(wide.image.width, 40);
  ASSERT_EQ(wide.image.height, 30);
  EXPECT_TRUE(wide.repair.invalid_mask.empty());
  EXPECT_TRUE(wide.outside_data_window.empty());
  EXPECT_EQ(wide.image.at(0, 0, 0), 1100.0f);
  EXPECT_EQ(wide.image.at(39, 29, 1), 1079.0f);
  EXPECT_NE(wide.repair.Summary("o.exr").find("reaches beyond its display window"),
            std::string::npos)
      << wide.repair.Summary("o.exr");
  // ReadImage places the pixels too (maps, masks), 0 outside the data window.
  const LoadedImage plain = ReadImage(region);
  EXPECT_EQ(plain.image.width, 40);
  EXPECT_EQ(plain.image.at(10, 5, 0), 1110.0f);
  EXPECT_EQ(plain.outside_data_window.at(0, 0), 1.0f);
}

// Two colour channels are neither grey nor RGB: refused, naming them, not
// read as grey with G dropped. Grey + alpha (Y, A) is read.
TEST_F(ImageIoTest, TwoColourChannelsAreRefused) {
  Image rg(6, 4, 2);
  rg.at(1, 1, 1) = 0.5f;
  WriteOptions opt;
  opt.format = PixelFormat::kFloat;
  opt.channel_names = {"R", "G"};
  WriteImage(Path("rg.exr"), rg, opt);
  try {
    ReadPhoto(Path("rg.exr"));
    ADD_FAILURE() << "an R, G file was read";
  } catch (const InputError& e) {
    const std::string what = e.what();
    EXPECT_NE(what.find("rg.exr: has 2 colour channels (R, G)"), std::string::npos) << what;
    EXPECT_EQ(e.exit_status(), 2);
  }
  opt.channel_names = {"Y", "A"};
  rg.at(1, 1, 1) = 1.0f;
  WriteImage(Path("ya.exr"), rg, opt);
  const LoadedImage ya = ReadPhoto(Path("ya.exr"));
  EXPECT_EQ(ya.image.channels, 3);
  EXPECT_EQ(ya.repair.transparent_pixels, 6 * 4 - 1);
}

}  // namespace
}  // namespace mb
