#include "calibrate/camera_file.h"

#include <cmath>
#include <filesystem>
#include <set>
#include <sstream>
#include <vector>

#include <yaml-cpp/yaml.h>
#include <opencv2/core.hpp>

#include "core/error.h"
#include "core/file_util.h"

namespace mb {
namespace {

// A skew below this fraction of fx is rounding (a calibration that fits none
// writes an exact 0).
constexpr double kMaxSkewPerFocal = 1e-6;

[[noreturn]] void Bad(const std::string& path, const std::string& what) {
  throw InputError(path + ": " + what);
}

std::string Number(double v) {
  std::ostringstream os;
  os << v;
  return os.str();
}

// The camera matrix (row-major, 9 values) and distortion coefficients into
// `file`, after checking that the camera model can hold them.
void SetIntrinsics(const std::string& path, const std::vector<double>& k,
                   const std::vector<double>& d, CameraFile* file) {
  if (k.size() != 9) Bad(path, "the camera matrix must be 3 x 3");
  for (double v : k) {
    if (!std::isfinite(v)) Bad(path, "the camera matrix holds a value that is not a finite number");
  }
  if (k[3] != 0.0 || k[6] != 0.0 || k[7] != 0.0 || k[8] != 1.0) {
    Bad(path, "the camera matrix must be [fx, 0, cx; 0, fy, cy; 0, 0, 1], but its row 2 is [" +
                  Number(k[3]) + ", ...] and row 3 [" + Number(k[6]) + ", " + Number(k[7]) + ", " +
                  Number(k[8]) + "]");
  }
  if (std::abs(k[1]) > kMaxSkewPerFocal * std::abs(k[0])) {
    Bad(path, "the camera matrix has a skew (" + Number(k[1]) +
                  "), which mirrorball's camera model does not have; calibrate without skew");
  }
  file->fx = k[0];
  file->fy = k[4];
  file->cx = k[2];
  file->cy = k[5];
  for (size_t i = 0; i < d.size(); ++i) {
    if (!std::isfinite(d[i])) Bad(path, "a distortion coefficient is not a finite number");
    if (i < 5) {
      file->distortion[i] = d[i];
    } else if (d[i] != 0.0) {
      Bad(path, "distortion coefficient " + std::to_string(i + 1) + " of " +
                    std::to_string(d.size()) + " is " + Number(d[i]) +
                    ": mirrorball's camera model has only OpenCV's first five (k1, k2, p1, p2, "
                    "k3); calibrate with those");
    }
  }
}

// --- OpenCV FileStorage -------------------------------------------------------

void ReadOpenCvSize(const cv::FileStorage& fs, const std::string& path, CameraFile* file) {
  const cv::FileNode w = fs["image_width"], h = fs["image_height"];
  if (w.empty() && h.empty()) return;
  if (!w.isInt() || !h.isInt() || int(w) < 1 || int(h) < 1) {
    Bad(path, "image_width and image_height must both be given, as whole numbers of pixels");
  }
  file->width = int(w);
  file->height = int(h);
}

// What an OpenCV exception of FileStorage says, in words: its what() names
// OpenCV's source file and function. A parse error carries "(LINE): problem"
// in `func` (OpenCV 4.6 passes its arguments in that order); a failed
// assertion is a field of the wrong kind or size.
std::string OpenCvProblem(const cv::Exception& e) {
  if (e.code == cv::Error::StsParseError) {
    const std::string& m = e.func;
    const size_t close = m.find("): ");
    if (m.rfind("(", 0) == 0 && close != std::string::npos) {
      return "line " + m.substr(1, close - 1) + ": " + m.substr(close + 3);
    }
    return "not valid YAML or XML";
  }
  return "a field of the wrong kind, or a matrix whose data does not match its rows and cols";
}

CameraFile ReadOpenCvFile(const std::string& path, const std::string& text) {
  CameraFile file;
  file.format = "OpenCV";
  try {
    cv::FileStorage fs(text, cv::FileStorage::READ | cv::FileStorage::MEMORY);
    if (!fs.isOpened()) Bad(path, "cannot read the OpenCV calibration file");
    cv::Mat k, d;
    fs["camera_matrix"] >> k;
    fs["distortion_coefficients"] >> d;
    if (k.empty()) fs["K"] >> k;
    if (d.empty()) fs["D"] >> d;
    if (k.rows != 3 || k.cols != 3 || k.channels() != 1) {
      Bad(path, "no 3x3 'camera_matrix' (as cv::calibrateCamera's sample writes)");
    }
    k.convertTo(k, CV_64F);
    std::vector<double> kv(k.begin<double>(), k.end<double>()), dv;
    if (!d.empty()) {
      d.convertTo(d, CV_64F);
      dv.assign(d.begin<double>(), d.end<double>());
    }
    SetIntrinsics(path, kv, dv, &file);
    ReadOpenCvSize(fs, path, &file);
  } catch (const cv::Exception& e) {
    Bad(path, "cannot parse the OpenCV calibration file: " + OpenCvProblem(e));
  }
  return file;
}

// --- Plain YAML (ROS camera_info) ---------------------------------------------

// yaml-cpp's message with the bytes it quotes from a binary file made '?'.
std::string Printable(std::string text) {
  for (char& c : text) {
    if (static_cast<unsigned char>(c) < 0x20 || static_cast<unsigned char>(c) >= 0x7f) c = '?';
  }
  return text;
}

void CheckUniqueKeys(const YAML::Node& map, const std::string& path, const std::string& where) {
  std::set<std::string> keys;
  for (const auto& item : map) {
    const std::string key = item.first.IsScalar() ? item.first.Scalar() : "";
    if (!keys.insert(key).second) Bad(path, where + "the key '" + key + "' is given twice");
  }
}

double YamlNumber(const YAML::Node& n, const std::string& path, const std::string& what) {
  if (!n.IsDefined()) Bad(path, what + " is missing");
  double v = 0.0;
  if (!n.IsScalar() || !YAML::convert<double>::decode(n, v) || !std::isfinite(v)) {
    Bad(path,
        what + " must be a finite number" + (n.IsScalar() ? " (got '" + n.Scalar() + "')" : ""));
  }
  return v;
}

// {rows, cols, data: [...]} (ROS; OpenCV's matrices have the same fields).
std::vector<double> YamlMatrix(const YAML::Node& root, const std::string& key,
                               const std::string& path) {
  const YAML::Node m = root[key];
  if (!m.IsMap() || !m["data"] || !m["data"].IsSequence()) {
    Bad(path, "'" + key + "' must be a map with rows, cols and a list 'data'");
  }
  CheckUniqueKeys(m, path, key + ": ");
  std::vector<double> data;
  for (size_t i = 0; i < m["data"].size(); ++i) {
    data.push_back(YamlNumber(m["data"][i], path, key + ".data[" + std::to_string(i) + "]"));
  }
  if (m["rows"] || m["cols"]) {
    const double rows = YamlNumber(m["rows"], path, key + ".rows");
    const double cols = YamlNumber(m["cols"], path, key + ".cols");
    if (!(rows >= 0 && cols >= 0) || rows * cols != static_cast<double>(data.size())) {
      Bad(path, key + " is " + Number(rows) + " x " + Number(cols) + " but its data has " +
                    std::to_string(data.size()) + " values");
    }
  }
  return data;
}

// The ROS distortion model's coefficients as OpenCV's, or a refusal.
void CheckDistortionModel(const YAML::Node& root, const std::string& path,
                          const std::vector<double>& d) {
  std::string model = "plumb_bob";  // what camera_calibration_parsers assume without one
  if (root["distortion_model"]) {
    if (!root["distortion_model"].IsScalar()) Bad(path, "distortion_model must be a name");
    model = root["distortion_model"].Scalar();
  }
  const std::string supported =
      ": mirrorball's camera model is OpenCV's k1, k2, p1, p2, k3 (ROS plumb_bob); calibrate the "
      "camera with plumb_bob";
  if (model == "plumb_bob") {
    if (d.size() > 5) {
      Bad(path,
          "distortion_model plumb_bob has 5 coefficients (k1, k2, p1, p2, k3), but "
          "distortion_coefficients has " +
              std::to_string(d.size()));
    }
  } else if (model == "rational_polynomial") {
    // k1, k2, p1, p2, k3, k4, k5, k6: plumb_bob when k4 = k5 = k6 = 0.
    if (d.size() > 8) Bad(path, "distortion_model rational_polynomial has 8 coefficients");
    for (size_t i = 5; i < d.size(); ++i) {
      if (d[i] != 0.0) {
        Bad(path, "distortion_model rational_polynomial with k4, k5, k6 not all 0" + supported);
      }
    }
  } else if (model == "equidistant" || model == "fisheye") {
    Bad(path, "distortion_model " + model + " (a fisheye model) is not supported" + supported);
  } else {
    Bad(path, "distortion_model '" + model + "' is not supported" + supported);
  }
}

CameraFile ReadYamlFile(const std::string& path, const std::string& text) {
  YAML::Node loaded;
  try {
    loaded = YAML::Load(text);
  } catch (const YAML::Exception& e) {
    Bad(path, "not a camera file: not valid YAML (line " + std::to_string(e.mark.line + 1) + ": " +
                  Printable(e.msg) + ")");
  }
  const YAML::Node& root = loaded;  // const: a look-up never adds a key
  if (!root.IsMap() || !root["camera_matrix"]) {
    Bad(path,
        "not a camera file: expected an OpenCV calibration (cv::FileStorage YAML beginning "
        "'%YAML', or XML) or a ROS camera_info YAML with camera_matrix and "
        "distortion_coefficients");
  }
  CheckUniqueKeys(root, path, "");
  CameraFile file;
  file.format = "ROS camera_info";
  if (root["camera_name"] && root["camera_name"].IsScalar()) {
    file.camera_name = root["camera_name"].Scalar();
  }
  const std::vector<double> k = YamlMatrix(root, "camera_matrix", path);
  std::vector<double> d;
  if (root["distortion_coefficients"]) d = YamlMatrix(root, "distortion_coefficients", path);
  CheckDistortionModel(root, path, d);
  SetIntrinsics(path, k, d, &file);
  if (root["image_width"] || root["image_height"]) {
    const double w = YamlNumber(root["image_width"], path, "image_width");
    const double h = YamlNumber(root["image_height"], path, "image_height");
    if (!(w >= 1 && h >= 1 && w <= 1e6 && h <= 1e6) || w != std::floor(w) || h != std::floor(h)) {
      Bad(path, "image_width and image_height must be whole numbers of pixels, 1 to 1000000");
    }
    file.width = static_cast<int>(w);
    file.height = static_cast<int>(h);
  }
  return file;
}

}  // namespace

CameraFile ReadCameraFile(const std::string& path) {
  std::error_code ec;
  if (!std::filesystem::is_regular_file(path, ec)) {
    Bad(path, std::string("cannot open the camera file: ") +
                  (!std::filesystem::exists(path, ec)        ? "no such file"
                   : std::filesystem::is_directory(path, ec) ? "is a folder"
                                                             : "not a regular file"));
  }
  const std::string text = ReadTextFile(path);
  // What the file begins with, after a byte-order mark and blank space.
  size_t start = text.rfind("\xEF\xBB\xBF", 0) == 0 ? 3 : 0;
  start = text.find_first_not_of(" \t\r\n", start);
  if (start == std::string::npos) Bad(path, "the camera file is empty");
  if (text.compare(start, 5, "%YAML") == 0 || text[start] == '<') {
    return ReadOpenCvFile(path, text);
  }
  try {
    return ReadYamlFile(path, text);
  } catch (const YAML::Exception& e) {  // a node of an unexpected kind
    Bad(path, "not a camera file this tool reads (" + e.msg + ")");
  }
}

}  // namespace mb
