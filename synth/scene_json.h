#pragma once
// The scene (synth/scene.h) as JSON: the input of `mirrorball render --scene`
// and, with derived values and the list of outputs, the truth file it writes.
// A truth file is itself a scene file: it re-renders the same photo.
//
// Include this header only where nlohmann::json is wanted (the target must
// link nlohmann_json::nlohmann_json itself; mb_synth links it privately).
// Others use SceneFromJsonText / SceneToJsonText / ReadSceneFile in
// synth/scene.h.
//
// Schema ("format": "mirrorball-synth-scene", "version": 1). Every field is
// optional on input (defaults as in synth/scene.h); unknown fields and wrong
// types are errors naming the field. Colours ("rgb") are [r, g, b] or one
// number for grey. Angles in degrees, lengths of the ball in any one unit.
//
//   image:  { width, height }                                  pixels
//   camera: { fx, fy, cx, cy, distortion: [k1, k2, p1, p2, k3] }
//           or { hfov_deg } instead of fx (fy = fx when missing); without
//           either, fx = 1000 * W / 512 (28.7 deg); cx, cy default to the
//           image centre ((W - 1) / 2, (H - 1) / 2).
//           Derived, written: hfov_deg, vfov_deg.
//   ball:   { center_in_cam: [x, y, z], radius,
//             reflectance: { model: "constant", value } | { model: "fresnel", n, k } }
//           or { center_px: [x, y], distance_over_radius, radius } instead of
//           center_in_cam (the ball's centre imaged at center_px).
//           Derived, written: eps, axis_in_cam, distance_over_radius,
//           angular_radius_deg, center_px, outline_ellipse ({ center_px,
//           semi_major_px, semi_minor_px, angle_deg } as core/outline.h, or
//           null with distortion), outline_points_px (360 points [x, y] or
//           null, see BallTruth).
//   env:    { file: PATH } or { generator: "constant" | "direction" | "checker" | "sky" },
//           scale, rotation: { yaw_deg, pitch_deg, roll_deg } or
//           { env_from_world: [9 numbers, row-major] } (world -> env frame).
//           Derived, written with yaw/pitch/roll: env_from_world.
//           constant: value (rgb). checker: cell_deg, line_deg, color_a,
//           color_b, line_color. sky: zenith, horizon, ground (rgb),
//           sun_direction ([x, y, z] in the env frame), sun_radiance (rgb),
//           sun_diameter_deg.
//   background: { type: "env" } | { type: "constant", value } | { type: "image", file }
//   sensor: { exposure_times_s: [..], gain, response: { type: "linear" | "srgb" |
//             "gamma" | "table", gamma, table: [..] }, noise: {
//             photons_at_full_scale, read_sigma }, seed, bits, jpeg_quality,
//             frame_offsets_px: [[dx, dy], ...] (one per exposure; optional) }
//   render: { supersample }
//   outputs: written by WriteRender, ignored on input: [{ file, exposure_time_s,
//             bits, encoding, and with frame offsets: offset_px, principal_px,
//             ball_center_px }]
//
// Derived values, when present on input, must agree with the ones computed
// from the scene (to 1e-9, pixels to 1e-6 px), so a hand-edited truth file
// cannot silently describe another scene; remove them when editing. The
// outline (outline_ellipse, outline_points_px) is output only and not
// checked.

#include <nlohmann/json.hpp>
#include <string>

#include "synth/scene.h"

namespace mb::synth {

// Insertion-ordered, so that files read in the order of the schema above.
using Json = nlohmann::ordered_json;

inline constexpr const char* kSceneFormat = "mirrorball-synth-scene";
inline constexpr int kSceneVersion = 1;

// Throws InputError "<source_name>: <field>: <problem>".
Scene SceneFromJson(const Json& json, const std::string& source_name);
Scene SceneFromJson(const nlohmann::json& json, const std::string& source_name);

// The scene with its derived values (when the geometry is valid). For every
// scene s: SceneToJson(SceneFromJson(SceneToJson(s))) == SceneToJson(s).
Json SceneToJson(const Scene& scene);

// Pretty-printed JSON (2 spaces) with arrays of numbers on one line, so that
// a truth file stays readable (360 outline points take 360 lines).
std::string FormatJson(const Json& json);

}  // namespace mb::synth
