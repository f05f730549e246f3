#include "pipeline/unwrap_report.h"

#include "core/json_util.h"

namespace mb {
namespace {

using nlohmann::json;

json CoverageJson(const UnwrapStats& s) {
  return {{"valid_fraction", s.valid_fraction},
          {"rim_band_fraction", s.rim_band_fraction},
          {"blind_cone_fraction", s.blind_cone_fraction},
          {"outside_photo_fraction", s.outside_photo_fraction},
          {"masked_fraction", s.masked_fraction},
          {"clipped_fraction", s.clipped_fraction},
          {"rim_band_px", s.rim_band_px},
          {"max_supersample_used", s.max_supersample_used}};
}

json PhotoJson(const UnwrapReport::Photo& p) {
  json j = {{"file", p.file},
            {"width", p.width},
            {"height", p.height},
            {"format", p.format},
            {"bits_per_sample", p.bits_per_sample},
            {"decoded_from_srgb", p.decoded_from_srgb},
            {"exif_orientation", p.exif_orientation},
            {"icc_profile", p.icc_profile},
            {"capture_time", p.capture_time ? json(*p.capture_time) : json(nullptr)},
            {"capture_utc_offset_s",
             p.capture_utc_offset_s ? json(*p.capture_utc_offset_s) : json(nullptr)},
            {"clipped_on_ball", {{"pixels", p.clipped_pixels}, {"fraction", p.clipped_fraction}}},
            {"repair",
             {{"nonfinite_pixels_masked", p.nonfinite_pixels_masked},
              {"transparent_pixels_masked", p.transparent_pixels_masked},
              {"outside_data_window_pixels_masked", p.outside_data_window_pixels_masked},
              {"negative_values_clamped", p.negative_values_clamped},
              {"map_pixels_masked", p.map_pixels_masked},
              {"channels", p.channels_note}}}};
  if (!p.note.empty()) j["note"] = p.note;
  return j;
}

json DetectionJson(const UnwrapReport::Detection& d) {
  return {
      {"ellipse", EllipseToJson(d.ellipse)},    {"rms_px", d.rms_px},
      {"visible_fraction", d.visible_fraction}, {"confidence", d.confidence},
      {"edge_points_used", d.edge_points_used}, {"edge_points_rejected", d.edge_points_rejected}};
}

json OcclusionsJson(const UnwrapReport::Occlusions& o) {
  json camera = {{"direction_in_output", ToJson(o.camera_direction_in_output)},
                 {"note", "the camera and the photographer appear around this direction"},
                 {"masked_within_deg", o.camera_masked_within_deg},
                 {"photo_pixels_masked", o.camera_photo_pixels_masked}};
  if (o.camera_latlong_px) camera["latlong_px"] = ToJson(*o.camera_latlong_px);
  json j = {
      {"camera", camera},
      {"user_mask",
       {{"file", o.user_mask_file}, {"photo_pixels_masked", o.user_mask_photo_pixels_masked}}}};
  if (o.outline_hidden_deg) {
    json sectors = json::array();
    for (const auto& [from, to] : *o.outline_hidden_deg) sectors.push_back({from, to});
    j["outline_hidden_deg"] = sectors;
    j["outline_note"] =
        "azimuths (0 = +x, towards +y) around the ball's centre where its outline was not "
        "seen: the frame edge, the stand or an occluder; a stand shows in the ball next to "
        "where it hides the outline (mask it with --mask)";
  }
  return j;
}

json ResamplingJson(const UnwrapReport::Resampling& r) {
  return {{"filter", SampleFilterName(r.filter)},
          {"mapping", BallMappingName(r.mapping)},
          {"rim_band_deg", r.rim_band_deg},
          {"rim_band_px", r.rim_band_px},
          {"rim_band_rule",
           {{"floor_deg", r.rim_band_floor_deg},
            {"outermost_pixel_deg", r.rim.floor_px_deg},
            {"uncertainty_deg", r.rim.uncertainty_deg},
            {"predicted_error_at_center_deg", r.rim.center_error_deg},
            {"decided_by", r.rim.reason}}},
          {"blind_cone_half_angle_deg", r.blind_cone_half_angle_deg}};
}

json MapJson(const UnwrapReport::Map& m) {
  return {{"file", m.file},
          {"projection", m.projection},
          {"width", m.width},
          {"height", m.height},
          {"coverage", CoverageJson(m.coverage)},
          {"values_clamped_to_half_max", m.values_clamped_to_half_max}};
}

}  // namespace

json EllipseToJson(const Ellipse& e) {
  return {{"center", ToJson(e.center_px)},
          {"axes", {e.semi_major_px, e.semi_minor_px}},
          {"angle_deg", e.angle_deg}};
}

std::string BallMappingName(BallMapping mapping) {
  return mapping == BallMapping::kFiniteDistance ? "finite-distance" : "orthographic";
}

json UnwrapReport::ToJson() const {
  json report;
  report["tool"] = tool;
  report["photo"] = PhotoJson(photo);
  if (bracket) report["bracket"] = *bracket;
  report["calibration"] = mb::ToJson(calibration);
  report["calibration"]["file"] = calibration_file;
  if (const auto& s = calibration.scaled) {
    report["calibration"]["scaled_from"] = {{"file", s->file},
                                            {"width", s->from_width},
                                            {"height", s->from_height},
                                            {"scale", {s->scale_x, s->scale_y}}};
  }
  if (detection) report["detection"] = DetectionJson(*detection);
  report["occlusions"] = OcclusionsJson(occlusions);
  if (previews) {
    report["previews"] = {
        {"exposure_stops", previews->exposure_stops},
        {"note", previews->from_bracket
                     ? "the bracket's reference exposure (log2 of its time in s) plus "
                       "--preview-exposure: the previews look like that photo"
                     : "--preview-exposure"}};
  }
  report["ball_image"] = {{"equivalent_radius_px", ball_image.equivalent_radius_px}};
  if (ball_image.ellipse) report["ball_image"]["ellipse"] = EllipseToJson(*ball_image.ellipse);
  report["resampling"] = ResamplingJson(resampling);
  report["reflectance"] = {
      {"model", reflectance.model},
      {"note", reflectance.corrected
                   ? "divided out of the maps at each texel's incidence angle"
                   : "not corrected: the maps hold what the ball reflects (real chrome reflects "
                     "about 0.5-0.7 of the light; use --reflectance to divide it out)"}};
  json map_list = json::array();
  for (const Map& m : maps) map_list.push_back(MapJson(m));
  report["maps"] = map_list;
  json timings = json::object();
  for (const auto& [name, seconds] : timings_s) timings[name + "_s"] = seconds;
  timings["total_s"] = total_s;
  report["timings"] = timings;
  return report;
}

}  // namespace mb
