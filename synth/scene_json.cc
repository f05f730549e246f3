#include "synth/scene_json.h"

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "core/error.h"
#include "core/frames.h"
#include "core/json_util.h"

namespace mb::synth {
namespace {

namespace fs = std::filesystem;

// Derived values on input must match the recomputed ones this closely: they
// were written with 17 significant digits, so anything looser means the
// scene was edited without them.
constexpr double kDerivedRelTolerance = 1e-9;
constexpr double kDerivedPixelTolerance = 1e-6;  // px

std::string Num(double v) {
  std::ostringstream os;
  os.precision(12);
  os << v;
  return os.str();
}

// Reads one JSON document with messages "<source>: <field>: <problem>".
class Reader {
 public:
  explicit Reader(std::string source) : source_(std::move(source)) {}

  [[noreturn]] void Fail(const std::string& path, const std::string& problem) const {
    throw InputError(source_ + ": " + path + ": " + problem);
  }

  void CheckObject(const Json& v, const std::string& path) const {
    if (!v.is_object()) Fail(path, std::string("must be an object (got ") + v.type_name() + ")");
  }

  // Every key of `obj` must be in `allowed`.
  void CheckKeys(const Json& obj, const std::string& path,
                 const std::vector<std::string>& allowed) const {
    CheckObject(obj, path);
    for (const auto& item : obj.items()) {
      if (std::find(allowed.begin(), allowed.end(), item.key()) == allowed.end()) {
        std::string known;
        for (const auto& a : allowed) known += (known.empty() ? "" : ", ") + a;
        Fail(Join(path, item.key()), "unknown field (known here: " + known + ")");
      }
    }
  }

  static std::string Join(const std::string& path, const std::string& key) {
    return path.empty() ? key : path + "." + key;
  }

  double Number(const Json& v, const std::string& path) const {
    if (!v.is_number()) Fail(path, std::string("must be a number (got ") + v.type_name() + ")");
    const double d = v.get<double>();
    if (!std::isfinite(d)) Fail(path, "must be finite");
    return d;
  }

  int Int(const Json& v, const std::string& path) const {
    if (!v.is_number_integer()) {
      Fail(path, std::string("must be an integer (got ") + v.type_name() + " " + v.dump() + ")");
    }
    const std::int64_t i = v.get<std::int64_t>();
    if (i < -(1LL << 30) || i > (1LL << 30)) Fail(path, "is out of range (" + v.dump() + ")");
    return static_cast<int>(i);
  }

  std::uint64_t Unsigned(const Json& v, const std::string& path) const {
    if (!v.is_number_unsigned()) {
      Fail(path, std::string("must be a non-negative integer (got ") + v.dump() + ")");
    }
    return v.get<std::uint64_t>();
  }

  std::string String(const Json& v, const std::string& path) const {
    if (!v.is_string()) Fail(path, std::string("must be a string (got ") + v.type_name() + ")");
    return v.get<std::string>();
  }

  std::vector<double> Numbers(const Json& v, const std::string& path) const {
    if (!v.is_array()) Fail(path, std::string("must be an array (got ") + v.type_name() + ")");
    std::vector<double> out;
    for (size_t i = 0; i < v.size(); ++i) {
      out.push_back(Number(v[i], path + "[" + std::to_string(i) + "]"));
    }
    return out;
  }

  std::vector<double> FixedNumbers(const Json& v, const std::string& path, size_t n) const {
    std::vector<double> out = Numbers(v, path);
    if (out.size() != n) {
      Fail(path,
           "must have " + std::to_string(n) + " numbers (got " + std::to_string(out.size()) + ")");
    }
    return out;
  }

  Eigen::Vector3d Vec3(const Json& v, const std::string& path) const {
    const std::vector<double> a = FixedNumbers(v, path, 3);
    return Eigen::Vector3d(a[0], a[1], a[2]);
  }

  Eigen::Vector2d Vec2(const Json& v, const std::string& path) const {
    const std::vector<double> a = FixedNumbers(v, path, 2);
    return Eigen::Vector2d(a[0], a[1]);
  }

  // [r, g, b] or one number for grey.
  Eigen::Vector3d Rgb(const Json& v, const std::string& path) const {
    if (v.is_number()) return Eigen::Vector3d::Constant(Number(v, path));
    if (!v.is_array()) {
      Fail(path, std::string("must be [r, g, b] or a number (got ") + v.type_name() + ")");
    }
    return Vec3(v, path);
  }

  // Compares a derived value given on input with the recomputed one.
  void CheckDerived(const std::string& path, double given, double computed,
                    double tolerance) const {
    if (!(std::abs(given - computed) <= tolerance * std::max(1.0, std::abs(computed)))) {
      Fail(path, "is " + Num(given) + " but the scene gives " + Num(computed) +
                     " (it is derived from the other fields; remove it after editing them)");
    }
  }

  const std::string& source() const { return source_; }

 private:
  std::string source_;
};

const Json* Find(const Json& obj, const char* key) {
  auto it = obj.find(key);
  return it == obj.end() ? nullptr : &*it;
}

Json Vec3Json(const Eigen::Vector3d& v) { return Json::array({v.x(), v.y(), v.z()}); }
Json Vec2Json(const Eigen::Vector2d& v) { return Json::array({v.x(), v.y()}); }

// Whether the derived ball values can be computed (ComputeBallTruth's
// preconditions) without validating the whole scene.
bool GeometryComputable(const Scene& s) {
  const Intrinsics& c = s.camera;
  if (!Camera::ValidationError(s.image.width_px, s.image.height_px, c.fx_px, c.fy_px, c.cx_px,
                               c.cy_px, c.distortion)
           .empty()) {
    return false;
  }
  return BallGeometryError(s.ball).empty();
}

double HfovDeg(int width_px, double fx_px) {
  return 2.0 * std::atan(0.5 * width_px / fx_px) * 180.0 / M_PI;
}

// ---------------------------------------------------------------- reading

void ReadImageSize(const Reader& rd, const Json& j, Scene* s) {
  rd.CheckKeys(j, "image", {"width", "height"});
  if (auto* v = Find(j, "width")) s->image.width_px = rd.Int(*v, "image.width");
  if (auto* v = Find(j, "height")) s->image.height_px = rd.Int(*v, "image.height");
}

void ReadCamera(const Reader& rd, const Json* j, Scene* s) {
  Intrinsics& c = s->camera;
  c.cx_px = 0.5 * (s->image.width_px - 1);
  c.cy_px = 0.5 * (s->image.height_px - 1);
  c.fx_px = c.fy_px = kDefaultFocalPerWidth * s->image.width_px;
  if (!j) return;
  rd.CheckKeys(*j, "camera", {"fx", "fy", "cx", "cy", "distortion", "hfov_deg", "vfov_deg"});
  const Json* fx = Find(*j, "fx");
  const Json* hfov = Find(*j, "hfov_deg");
  if (fx) {
    c.fx_px = rd.Number(*fx, "camera.fx");
  } else if (hfov) {
    const double deg = rd.Number(*hfov, "camera.hfov_deg");
    if (!(deg > 0.0 && deg < 180.0)) rd.Fail("camera.hfov_deg", "must be in (0, 180)");
    if (s->image.width_px <= 0) rd.Fail("image.width", "must be positive");
    c.fx_px = FocalFromHorizontalFov(s->image.width_px, deg);
  }
  c.fy_px = c.fx_px;
  if (auto* v = Find(*j, "fy")) c.fy_px = rd.Number(*v, "camera.fy");
  if (auto* v = Find(*j, "cx")) c.cx_px = rd.Number(*v, "camera.cx");
  if (auto* v = Find(*j, "cy")) c.cy_px = rd.Number(*v, "camera.cy");
  if (auto* v = Find(*j, "distortion")) {
    std::vector<double> d = rd.Numbers(*v, "camera.distortion");
    if (d.size() == 4) d.push_back(0.0);
    if (d.size() != 5) {
      rd.Fail("camera.distortion",
              "must be [k1, k2, p1, p2, k3] (got " + std::to_string(d.size()) + " numbers)");
    }
    std::copy(d.begin(), d.end(), c.distortion.begin());
  }
  // Derived fields: only meaningful with a usable focal length.
  if (fx && hfov && c.fx_px > 0.0 && s->image.width_px > 0) {
    rd.CheckDerived("camera.hfov_deg", rd.Number(*hfov, "camera.hfov_deg"),
                    HfovDeg(s->image.width_px, c.fx_px), kDerivedRelTolerance);
  }
  if (auto* v = Find(*j, "vfov_deg")) {
    const double given = rd.Number(*v, "camera.vfov_deg");
    if (c.fy_px > 0.0 && s->image.height_px > 0) {
      rd.CheckDerived("camera.vfov_deg", given, HfovDeg(s->image.height_px, c.fy_px),
                      kDerivedRelTolerance);
    }
  }
}

void ReadReflectance(const Reader& rd, const Json& j, ReflectanceSpec* r) {
  const std::string path = "ball.reflectance";
  rd.CheckObject(j, path);
  const Json* model = Find(j, "model");
  const std::string name = model ? rd.String(*model, path + ".model") : "constant";
  if (name == "constant") {
    rd.CheckKeys(j, path, {"model", "value"});
    r->model = ReflectanceModel::kConstant;
    if (auto* v = Find(j, "value")) r->value = rd.Number(*v, path + ".value");
  } else if (name == "fresnel") {
    rd.CheckKeys(j, path, {"model", "n", "k"});
    r->model = ReflectanceModel::kFresnel;
    if (auto* v = Find(j, "n")) r->n = rd.Number(*v, path + ".n");
    if (auto* v = Find(j, "k")) r->k = rd.Number(*v, path + ".k");
  } else {
    rd.Fail(path + ".model", "must be \"constant\" or \"fresnel\" (got \"" + name + "\")");
  }
}

void ReadBall(const Reader& rd, const Json& j, Scene* s) {
  rd.CheckKeys(
      j, "ball",
      {"center_in_cam", "radius", "center_px", "distance_over_radius", "reflectance", "eps",
       "axis_in_cam", "angular_radius_deg", "outline_ellipse", "outline_points_px"});
  BallSpec& b = s->ball;
  if (auto* v = Find(j, "radius")) b.radius = rd.Number(*v, "ball.radius");
  if (auto* v = Find(j, "reflectance")) ReadReflectance(rd, *v, &s->reflectance);
  const Json* center = Find(j, "center_in_cam");
  const Json* center_px = Find(j, "center_px");
  const Json* ratio = Find(j, "distance_over_radius");
  if (center) {
    b.center_in_cam = rd.Vec3(*center, "ball.center_in_cam");
  } else if (center_px || ratio) {
    if (!center_px || !ratio) {
      rd.Fail(center_px ? "ball.distance_over_radius" : "ball.center_px",
              "is needed to place the ball by its pixel (or give ball.center_in_cam)");
    }
    try {
      b.center_in_cam =
          BallCenterFromPixel(*s, rd.Vec2(*center_px, "ball.center_px"),
                              rd.Number(*ratio, "ball.distance_over_radius"), b.radius);
    } catch (const InputError& e) {
      throw InputError(rd.source() + ": " + e.what());
    }
    return;  // everything else derived from these
  }
  if (!GeometryComputable(*s)) return;  // ValidateScene reports the problem
  const BallTruth t = ComputeBallTruth(*s, 0);
  if (auto* v = Find(j, "eps")) {
    rd.CheckDerived("ball.eps", rd.Number(*v, "ball.eps"), t.eps, kDerivedRelTolerance);
  }
  if (ratio) {
    rd.CheckDerived("ball.distance_over_radius", rd.Number(*ratio, "ball.distance_over_radius"),
                    t.distance_over_radius, kDerivedRelTolerance);
  }
  if (auto* v = Find(j, "angular_radius_deg")) {
    rd.CheckDerived("ball.angular_radius_deg", rd.Number(*v, "ball.angular_radius_deg"),
                    t.angular_radius_deg, kDerivedRelTolerance);
  }
  if (auto* v = Find(j, "axis_in_cam")) {
    const Eigen::Vector3d a = rd.Vec3(*v, "ball.axis_in_cam");
    for (int i = 0; i < 3; ++i) {
      rd.CheckDerived("ball.axis_in_cam", a[i], t.axis_in_cam[i], kDerivedRelTolerance);
    }
  }
  if (center_px && !center_px->is_null()) {
    const Eigen::Vector2d p = rd.Vec2(*center_px, "ball.center_px");
    if (!t.center_px) rd.Fail("ball.center_px", "the ball's centre cannot be projected");
    for (int i = 0; i < 2; ++i) {
      rd.CheckDerived("ball.center_px", p[i], (*t.center_px)[i], kDerivedPixelTolerance);
    }
  }
}

void ReadRotation(const Reader& rd, const Json& j, EnvRotation* r) {
  const std::string path = "env.rotation";
  rd.CheckKeys(j, path, {"yaw_deg", "pitch_deg", "roll_deg", "env_from_world"});
  const Json* yaw = Find(j, "yaw_deg");
  const Json* pitch = Find(j, "pitch_deg");
  const Json* roll = Find(j, "roll_deg");
  const Json* matrix = Find(j, "env_from_world");
  Eigen::Matrix3d m = Eigen::Matrix3d::Identity();
  if (matrix) {
    const std::vector<double> a = rd.FixedNumbers(*matrix, path + ".env_from_world", 9);
    for (int i = 0; i < 9; ++i) m(i / 3, i % 3) = a[i];
  }
  if (yaw || pitch || roll || !matrix) {
    r->from_yaw_pitch_roll = true;
    if (yaw) r->yaw_deg = rd.Number(*yaw, path + ".yaw_deg");
    if (pitch) r->pitch_deg = rd.Number(*pitch, path + ".pitch_deg");
    if (roll) r->roll_deg = rd.Number(*roll, path + ".roll_deg");
    if (matrix) {
      const Eigen::Matrix3d computed = r->EnvFromWorld();
      for (int i = 0; i < 9; ++i) {
        rd.CheckDerived(path + ".env_from_world", m(i / 3, i % 3), computed(i / 3, i % 3),
                        kDerivedRelTolerance);
      }
    }
  } else {
    r->from_yaw_pitch_roll = false;
    r->matrix = m;
  }
}

void ReadEnv(const Reader& rd, const Json& j, EnvSpec* e) {
  rd.CheckObject(j, "env");
  const Json* file = Find(j, "file");
  const Json* generator = Find(j, "generator");
  if (file && generator) rd.Fail("env", "give either \"file\" or \"generator\", not both");
  std::vector<std::string> allowed = {"scale", "rotation"};
  std::string name;
  if (file) {
    e->source = EnvSource::kFile;
    e->file = rd.String(*file, "env.file");
    allowed.push_back("file");
  } else if (generator) {
    name = rd.String(*generator, "env.generator");
    allowed.push_back("generator");
    if (name == "constant") {
      e->source = EnvSource::kConstant;
      allowed.push_back("value");
    } else if (name == "direction") {
      e->source = EnvSource::kDirection;
    } else if (name == "checker") {
      e->source = EnvSource::kChecker;
      allowed.insert(allowed.end(), {"cell_deg", "line_deg", "color_a", "color_b", "line_color"});
    } else if (name == "sky") {
      e->source = EnvSource::kSky;
      allowed.insert(allowed.end(), {"zenith", "horizon", "ground", "sun_direction", "sun_radiance",
                                     "sun_diameter_deg"});
    } else {
      rd.Fail("env.generator",
              "must be \"constant\", \"direction\", \"checker\" or \"sky\" (got \"" + name + "\")");
    }
  } else {
    e->source = EnvSource::kConstant;
    allowed.push_back("value");
  }
  rd.CheckKeys(j, "env", allowed);
  if (auto* v = Find(j, "scale")) e->scale = rd.Number(*v, "env.scale");
  if (auto* v = Find(j, "rotation")) ReadRotation(rd, *v, &e->rotation);
  if (auto* v = Find(j, "value")) e->constant_rgb = rd.Rgb(*v, "env.value");
  CheckerParams& c = e->checker;
  if (auto* v = Find(j, "cell_deg")) c.cell_deg = rd.Number(*v, "env.cell_deg");
  if (auto* v = Find(j, "line_deg")) c.line_deg = rd.Number(*v, "env.line_deg");
  if (auto* v = Find(j, "color_a")) c.rgb_a = rd.Rgb(*v, "env.color_a");
  if (auto* v = Find(j, "color_b")) c.rgb_b = rd.Rgb(*v, "env.color_b");
  if (auto* v = Find(j, "line_color")) c.line_rgb = rd.Rgb(*v, "env.line_color");
  SkyParams& k = e->sky;
  if (auto* v = Find(j, "zenith")) k.zenith_rgb = rd.Rgb(*v, "env.zenith");
  if (auto* v = Find(j, "horizon")) k.horizon_rgb = rd.Rgb(*v, "env.horizon");
  if (auto* v = Find(j, "ground")) k.ground_rgb = rd.Rgb(*v, "env.ground");
  if (auto* v = Find(j, "sun_direction")) k.sun_dir_in_env = rd.Vec3(*v, "env.sun_direction");
  if (auto* v = Find(j, "sun_radiance")) k.sun_rgb = rd.Rgb(*v, "env.sun_radiance");
  if (auto* v = Find(j, "sun_diameter_deg")) {
    k.sun_diameter_deg = rd.Number(*v, "env.sun_diameter_deg");
  }
}

void ReadBackground(const Reader& rd, const Json& j, BackgroundSpec* b) {
  rd.CheckObject(j, "background");
  const Json* type = Find(j, "type");
  const std::string name = type ? rd.String(*type, "background.type") : "env";
  if (name == "env") {
    rd.CheckKeys(j, "background", {"type"});
    b->kind = BackgroundKind::kEnv;
  } else if (name == "constant") {
    rd.CheckKeys(j, "background", {"type", "value"});
    b->kind = BackgroundKind::kConstant;
    if (auto* v = Find(j, "value")) b->rgb = rd.Rgb(*v, "background.value");
  } else if (name == "image") {
    rd.CheckKeys(j, "background", {"type", "file"});
    b->kind = BackgroundKind::kImage;
    const Json* file = Find(j, "file");
    if (!file) rd.Fail("background.file", "is required for type \"image\"");
    b->file = rd.String(*file, "background.file");
  } else {
    rd.Fail("background.type", "must be \"env\", \"constant\" or \"image\" (got \"" + name + "\")");
  }
}

void ReadSensor(const Reader& rd, const Json& j, SensorSpec* s) {
  rd.CheckKeys(j, "sensor",
               {"exposure_times_s", "gain", "response", "noise", "seed", "bits", "jpeg_quality",
                "frame_offsets_px"});
  if (auto* v = Find(j, "exposure_times_s")) {
    s->exposure_times_s = rd.Numbers(*v, "sensor.exposure_times_s");
  }
  if (auto* v = Find(j, "gain")) s->gain = rd.Number(*v, "sensor.gain");
  if (auto* v = Find(j, "seed")) s->seed = rd.Unsigned(*v, "sensor.seed");
  if (auto* v = Find(j, "bits")) s->bits = rd.Int(*v, "sensor.bits");
  if (auto* v = Find(j, "jpeg_quality")) s->jpeg_quality = rd.Int(*v, "sensor.jpeg_quality");
  if (auto* v = Find(j, "frame_offsets_px")) {
    const std::string path = "sensor.frame_offsets_px";
    if (!v->is_array())
      rd.Fail(path, std::string("must be an array of [dx, dy] (got ") + v->type_name() + ")");
    s->frame_offsets_px.clear();
    for (size_t i = 0; i < v->size(); ++i) {
      s->frame_offsets_px.push_back(rd.Vec2((*v)[i], path + "[" + std::to_string(i) + "]"));
    }
  }
  if (auto* v = Find(j, "response")) {
    const std::string path = "sensor.response";
    rd.CheckObject(*v, path);
    const Json* type = Find(*v, "type");
    const std::string name = type ? rd.String(*type, path + ".type") : "srgb";
    ResponseSpec& r = s->response;
    if (name == "linear" || name == "srgb") {
      rd.CheckKeys(*v, path, {"type"});
      r.kind = name == "linear" ? ResponseKind::kLinear : ResponseKind::kSrgb;
    } else if (name == "gamma") {
      rd.CheckKeys(*v, path, {"type", "gamma"});
      r.kind = ResponseKind::kGamma;
      if (auto* g = Find(*v, "gamma")) r.gamma = rd.Number(*g, path + ".gamma");
    } else if (name == "table") {
      rd.CheckKeys(*v, path, {"type", "table"});
      r.kind = ResponseKind::kTable;
      const Json* t = Find(*v, "table");
      if (!t) rd.Fail(path + ".table", "is required for type \"table\"");
      r.table = rd.Numbers(*t, path + ".table");
    } else {
      rd.Fail(path + ".type",
              "must be \"linear\", \"srgb\", \"gamma\" or \"table\" (got \"" + name + "\")");
    }
  }
  if (auto* v = Find(j, "noise")) {
    rd.CheckKeys(*v, "sensor.noise", {"photons_at_full_scale", "read_sigma"});
    if (auto* p = Find(*v, "photons_at_full_scale")) {
      s->noise.photons_at_full_scale = rd.Number(*p, "sensor.noise.photons_at_full_scale");
    }
    if (auto* p = Find(*v, "read_sigma")) {
      s->noise.read_sigma = rd.Number(*p, "sensor.noise.read_sigma");
    }
  }
}

// ---------------------------------------------------------------- writing

const char* GeneratorName(EnvSource source) {
  switch (source) {
    case EnvSource::kConstant:
      return "constant";
    case EnvSource::kDirection:
      return "direction";
    case EnvSource::kChecker:
      return "checker";
    case EnvSource::kSky:
      return "sky";
    case EnvSource::kFile:
      break;
  }
  return "";
}

Json EnvToJson(const EnvSpec& e) {
  Json j = Json::object();
  if (e.source == EnvSource::kFile) {
    j["file"] = e.file;
  } else {
    j["generator"] = GeneratorName(e.source);
  }
  switch (e.source) {
    case EnvSource::kConstant:
      j["value"] = Vec3Json(e.constant_rgb);
      break;
    case EnvSource::kChecker:
      j["cell_deg"] = e.checker.cell_deg;
      j["line_deg"] = e.checker.line_deg;
      j["color_a"] = Vec3Json(e.checker.rgb_a);
      j["color_b"] = Vec3Json(e.checker.rgb_b);
      j["line_color"] = Vec3Json(e.checker.line_rgb);
      break;
    case EnvSource::kSky:
      j["zenith"] = Vec3Json(e.sky.zenith_rgb);
      j["horizon"] = Vec3Json(e.sky.horizon_rgb);
      j["ground"] = Vec3Json(e.sky.ground_rgb);
      j["sun_direction"] = Vec3Json(e.sky.sun_dir_in_env);
      j["sun_radiance"] = Vec3Json(e.sky.sun_rgb);
      j["sun_diameter_deg"] = e.sky.sun_diameter_deg;
      break;
    case EnvSource::kFile:
    case EnvSource::kDirection:
      break;
  }
  j["scale"] = e.scale;
  Json rot = Json::object();
  if (e.rotation.from_yaw_pitch_roll) {
    rot["yaw_deg"] = e.rotation.yaw_deg;
    rot["pitch_deg"] = e.rotation.pitch_deg;
    rot["roll_deg"] = e.rotation.roll_deg;
  }
  const Eigen::Matrix3d m = e.rotation.EnvFromWorld();
  Json rows = Json::array();
  for (int i = 0; i < 9; ++i) rows.push_back(m(i / 3, i % 3));
  rot["env_from_world"] = rows;
  j["rotation"] = rot;
  return j;
}

Json ResponseToJson(const ResponseSpec& r) {
  switch (r.kind) {
    case ResponseKind::kLinear:
      return Json{{"type", "linear"}};
    case ResponseKind::kSrgb:
      return Json{{"type", "srgb"}};
    case ResponseKind::kGamma:
      return Json{{"type", "gamma"}, {"gamma", r.gamma}};
    case ResponseKind::kTable:
      return Json{{"type", "table"}, {"table", r.table}};
  }
  return Json();
}

bool IsScalar(const Json& j) { return !j.is_object() && !j.is_array(); }

bool IsFlatArray(const Json& j) {
  return j.is_array() && std::all_of(j.begin(), j.end(), IsScalar);
}

void Format(const Json& j, int indent, std::string* out) {
  const std::string pad(indent + 2, ' ');
  if (IsScalar(j) || j.empty()) {
    *out += j.dump();
  } else if (IsFlatArray(j)) {
    *out += "[";
    for (size_t i = 0; i < j.size(); ++i) *out += (i ? ", " : "") + j[i].dump();
    *out += "]";
  } else if (j.is_array()) {
    *out += "[\n";
    for (size_t i = 0; i < j.size(); ++i) {
      *out += pad;
      Format(j[i], indent + 2, out);
      *out += i + 1 < j.size() ? ",\n" : "\n";
    }
    *out += std::string(indent, ' ') + "]";
  } else {
    *out += "{\n";
    size_t i = 0;
    for (const auto& item : j.items()) {
      *out += pad + Json(item.key()).dump() + ": ";
      Format(item.value(), indent + 2, out);
      *out += ++i < j.size() ? ",\n" : "\n";
    }
    *out += std::string(indent, ' ') + "}";
  }
}

}  // namespace

std::string FormatJson(const Json& json) {
  std::string out;
  Format(json, 0, &out);
  return out + "\n";
}

Scene SceneFromJson(const Json& json, const std::string& source_name) {
  const Reader rd(source_name);
  rd.CheckKeys(json, "(top level)",
               {"format", "version", "comment", "image", "camera", "ball", "env", "background",
                "sensor", "render", "outputs", "generated_by"});
  if (auto* v = Find(json, "format")) {
    if (rd.String(*v, "format") != kSceneFormat) {
      rd.Fail("format", "must be \"" + std::string(kSceneFormat) + "\" (got " + v->dump() + ")");
    }
  }
  if (auto* v = Find(json, "version")) {
    if (rd.Int(*v, "version") != kSceneVersion) {
      rd.Fail("version", "this program reads version " + std::to_string(kSceneVersion) + " (got " +
                             v->dump() + ")");
    }
  }
  if (auto* v = Find(json, "comment")) rd.String(*v, "comment");
  Scene s;
  if (auto* v = Find(json, "image")) ReadImageSize(rd, *v, &s);
  ReadCamera(rd, Find(json, "camera"), &s);
  if (auto* v = Find(json, "env")) ReadEnv(rd, *v, &s.env);
  if (auto* v = Find(json, "background")) ReadBackground(rd, *v, &s.background);
  if (auto* v = Find(json, "sensor")) ReadSensor(rd, *v, &s.sensor);
  if (auto* v = Find(json, "render")) {
    rd.CheckKeys(*v, "render", {"supersample"});
    if (auto* ss = Find(*v, "supersample"))
      s.render.supersample = rd.Int(*ss, "render.supersample");
  }
  if (auto* v = Find(json, "ball")) ReadBall(rd, *v, &s);  // last: needs the camera
  return s;
}

Scene SceneFromJson(const nlohmann::json& json, const std::string& source_name) {
  return SceneFromJson(Json::parse(json.dump()), source_name);
}

Json SceneToJson(const Scene& s) {
  Json j = Json::object();
  j["format"] = kSceneFormat;
  j["version"] = kSceneVersion;
  j["image"] = {{"width", s.image.width_px}, {"height", s.image.height_px}};
  Json cam = Json::object();
  cam["fx"] = s.camera.fx_px;
  cam["fy"] = s.camera.fy_px;
  cam["cx"] = s.camera.cx_px;
  cam["cy"] = s.camera.cy_px;
  cam["distortion"] = s.camera.distortion;
  if (s.camera.fx_px > 0.0 && s.camera.fy_px > 0.0) {
    cam["hfov_deg"] = HfovDeg(s.image.width_px, s.camera.fx_px);
    cam["vfov_deg"] = HfovDeg(s.image.height_px, s.camera.fy_px);
  }
  j["camera"] = cam;

  Json ball = Json::object();
  ball["center_in_cam"] = Vec3Json(s.ball.center_in_cam);
  ball["radius"] = s.ball.radius;
  if (s.reflectance.model == ReflectanceModel::kConstant) {
    ball["reflectance"] = {{"model", "constant"}, {"value", s.reflectance.value}};
  } else {
    ball["reflectance"] = {{"model", "fresnel"}, {"n", s.reflectance.n}, {"k", s.reflectance.k}};
  }
  if (GeometryComputable(s)) {
    const BallTruth t = ComputeBallTruth(s);
    ball["eps"] = t.eps;
    ball["distance_over_radius"] = t.distance_over_radius;
    ball["angular_radius_deg"] = t.angular_radius_deg;
    ball["axis_in_cam"] = Vec3Json(t.axis_in_cam);
    ball["center_px"] = t.center_px ? Vec2Json(*t.center_px) : Json();
    if (t.outline_ellipse) {
      const Ellipse& e = *t.outline_ellipse;
      ball["outline_ellipse"] = {{"center_px", Vec2Json(e.center_px)},
                                 {"semi_major_px", e.semi_major_px},
                                 {"semi_minor_px", e.semi_minor_px},
                                 {"angle_deg", e.angle_deg}};
    } else {
      ball["outline_ellipse"] = nullptr;
    }
    Json points = Json::array();
    for (const auto& p : t.outline_points_px) points.push_back(p ? Vec2Json(*p) : Json());
    ball["outline_points_px"] = points;
  }
  j["ball"] = ball;

  j["env"] = EnvToJson(s.env);
  switch (s.background.kind) {
    case BackgroundKind::kEnv:
      j["background"] = {{"type", "env"}};
      break;
    case BackgroundKind::kConstant:
      j["background"] = {{"type", "constant"}, {"value", Vec3Json(s.background.rgb)}};
      break;
    case BackgroundKind::kImage:
      j["background"] = {{"type", "image"}, {"file", s.background.file}};
      break;
  }
  Json sensor = Json::object();
  sensor["exposure_times_s"] = s.sensor.exposure_times_s;
  sensor["gain"] = s.sensor.gain;
  sensor["response"] = ResponseToJson(s.sensor.response);
  sensor["noise"] = {{"photons_at_full_scale", s.sensor.noise.photons_at_full_scale},
                     {"read_sigma", s.sensor.noise.read_sigma}};
  sensor["seed"] = s.sensor.seed;
  sensor["bits"] = s.sensor.bits;
  sensor["jpeg_quality"] = s.sensor.jpeg_quality;
  // Only when given, so that files without camera shake stay as they were.
  if (!s.sensor.frame_offsets_px.empty()) {
    Json offsets = Json::array();
    for (const Eigen::Vector2d& d : s.sensor.frame_offsets_px) offsets.push_back(Vec2Json(d));
    sensor["frame_offsets_px"] = offsets;
  }
  j["sensor"] = sensor;
  j["render"] = {{"supersample", s.render.supersample}};
  return j;
}

Scene SceneFromJsonText(const std::string& text, const std::string& source_name) {
  return SceneFromJson(ParseOrderedJson(text, source_name), source_name);
}

std::string SceneToJsonText(const Scene& scene) { return FormatJson(SceneToJson(scene)); }

Scene ReadSceneFile(const std::string& path) {
  std::error_code ec;
  if (!fs::exists(path, ec)) throw InputError(path + ": no such file");
  if (fs::is_directory(path, ec)) throw InputError(path + ": is a folder, not a scene file");
  std::ifstream in(path, std::ios::binary);
  if (!in) throw InputError(path + ": cannot open for reading");
  std::ostringstream text;
  text << in.rdbuf();
  if (in.bad()) throw InputError(path + ": read failed");
  Scene s = SceneFromJsonText(text.str(), path);
  const fs::path base = fs::path(path).parent_path();
  auto resolve = [&](std::string* p) {
    if (!p->empty() && fs::path(*p).is_relative()) *p = (base / *p).lexically_normal().string();
  };
  resolve(&s.env.file);
  resolve(&s.background.file);
  return s;
}

}  // namespace mb::synth
