"""POV-Ray scenes of mirror balls, and the truth computed from each scene.

An independent check of the detector and the whole pipeline: the photos are
made by POV-Ray 3.7 (Debian's `povray`), not by the project's own renderer,
and the truth here is computed from the scene's numbers alone, with no code of
the project.

Conventions (docs/conventions.md):
- The camera is in pixel units: `direction <0,0,f> right <W,0,0> up <0,H,0>`,
  so f is the focal length in pixels. POV-Ray shoots pixel (i, j) through
  ((i + 0.5) / W, (j + 0.5) / H) of the frame, so the principal point in
  OpenCV's convention (the centre of pixel (0,0) at (0,0)) is
  ((W - 1) / 2, (H - 1) / 2). A white sphere rendered with 32x32 samples per
  pixel has its image moments 0.002 px from the ellipse computed here.
- POV-Ray is left-handed with y up: a point (x, y, z) of the OpenCV camera
  frame (x right, y down, z forward) is <x, -y, z> in the scene.
- Lengths in the scene are in ball radii of the main ball (the first).
"""

import json
import math

# ---------------------------------------------------------------- geometry


def _mat_mul(a, b):
    return [[sum(a[i][t] * b[t][j] for t in range(3)) for j in range(3)] for i in range(3)]


def sphere_outline(center, radius, f, cx, cy):
    """The image of a sphere's silhouette (a conic) as an ellipse.

    center: the sphere's centre in the OpenCV camera frame; radius in the same
    units. Returns dict(center_px, semi_major_px, semi_minor_px, angle_deg),
    the angle being that of the major axis from +x towards +y, in [0, 180).
    The cone of rays v tangent to the sphere is (v.C)^2 = |v|^2 (|C|^2 - r^2);
    with v = K^-1 (u, v, 1) it is the conic Q = K^-T M K^-1 in pixels.
    """
    c2 = sum(c * c for c in center)
    k = c2 - radius * radius
    if k <= 0 or center[2] <= 0:
        raise ValueError("the camera is inside the sphere or it is behind it")
    m = [[center[i] * center[j] - (k if i == j else 0.0) for j in range(3)] for i in range(3)]
    ki = [[1.0 / f, 0.0, -cx / f], [0.0, 1.0 / f, -cy / f], [0.0, 0.0, 1.0]]
    kit = [[ki[j][i] for j in range(3)] for i in range(3)]
    q = _mat_mul(kit, _mat_mul(m, ki))
    if q[0][0] + q[1][1] < 0:  # the sign that makes the quadratic part positive definite
        q = [[-x for x in row] for row in q]
    a, b, c = q[0][0], 2.0 * q[0][1], q[1][1]
    d, e, g = 2.0 * q[0][2], 2.0 * q[1][2], q[2][2]
    den = 4.0 * a * c - b * b
    if den <= 0:
        raise ValueError("the silhouette is not an ellipse (the sphere reaches behind the camera)")
    x0 = (b * e - 2.0 * c * d) / den
    y0 = (b * d - 2.0 * a * e) / den
    f0 = a * x0 * x0 + b * x0 * y0 + c * y0 * y0 + d * x0 + e * y0 + g
    tr, det = a + c, a * c - b * b / 4.0
    s = math.sqrt(max(tr * tr / 4.0 - det, 0.0))
    l_small, l_large = tr / 2.0 - s, tr / 2.0 + s  # eigenvalues of [[a, b/2], [b/2, c]]
    semi_major = math.sqrt(-f0 / l_small)
    semi_minor = math.sqrt(-f0 / l_large)
    # The major axis is the eigenvector of the smaller eigenvalue.
    if abs(b) < 1e-300:
        angle = 0.0 if a <= c else 90.0
    else:
        angle = math.degrees(math.atan2(l_small - a, b / 2.0))
    angle %= 180.0
    return {"center_px": [x0, y0], "semi_major_px": semi_major, "semi_minor_px": semi_minor,
            "angle_deg": angle}


def ellipse_point(el, t):
    a, b = el["semi_major_px"], el["semi_minor_px"]
    th = math.radians(el["angle_deg"])
    x = a * math.cos(t)
    y = b * math.sin(t)
    return (el["center_px"][0] + x * math.cos(th) - y * math.sin(th),
            el["center_px"][1] + x * math.sin(th) + y * math.cos(th))


def in_frame_fraction(el, width, height, n=3600):
    """Fraction of the outline's length inside the frame [-0.5, W-0.5] x [-0.5, H-0.5]."""
    inside = total = 0.0
    prev = ellipse_point(el, 0.0)
    for i in range(1, n + 1):
        p = ellipse_point(el, 2.0 * math.pi * i / n)
        seg = math.hypot(p[0] - prev[0], p[1] - prev[1])
        mx, my = (p[0] + prev[0]) / 2.0, (p[1] + prev[1]) / 2.0
        total += seg
        if -0.5 <= mx <= width - 0.5 and -0.5 <= my <= height - 0.5:
            inside += seg
        prev = p
    return inside / total


# ------------------------------------------------------------------ scenes


def _vec(v):
    return "<%.10g, %.10g, %.10g>" % tuple(v)


def _pov_point(p_cv):
    """OpenCV camera frame -> POV-Ray scene."""
    return (p_cv[0], -p_cv[1], p_cv[2])


MIRROR = "finish { ambient 0 diffuse 0 specular 0 reflection { 1.0 } }"
CHROME = ("finish { ambient 0 diffuse 0 specular 0 "
          "reflection { 0.6, 1.0 fresnel on metallic 0.2 } conserve_energy }")
# Fresnel reflection needs an index of refraction.
CHROME_INTERIOR = "interior { ior 2.5 }"

WALL_PATTERNS = {
    # name: POV-Ray pigment, in wall units of one ball radius
    "checker": "checker rgb <0.85,0.85,0.8> rgb <0.08,0.08,0.1> scale 0.5",
    "brick": "brick rgb <0.75,0.72,0.7> rgb <0.55,0.18,0.12> brick_size <0.8,0.35,0.8> "
             "mortar 0.06 scale 0.6",
    "granite": "granite color_map { [0 rgb <0.1,0.1,0.12>] [0.5 rgb <0.6,0.55,0.5>] "
               "[1 rgb <0.95,0.95,0.9>] } scale 2",
    "stripes": "gradient x color_map { [0 rgb 0.9] [0.5 rgb 0.9] [0.5 rgb 0.1] [1 rgb 0.1] } "
               "scale 0.7 rotate z*30",
    "wood": "wood color_map { [0 rgb <0.55,0.35,0.15>] [0.6 rgb <0.35,0.2,0.08>] "
            "[1 rgb <0.7,0.5,0.25>] } turbulence 0.1 scale 0.4 rotate x*90",
    # Concentric rings centred on the ball: circles larger than the ball.
    "onion": "onion color_map { [0 rgb 0.85] [0.5 rgb 0.85] [0.5 rgb 0.15] [1 rgb 0.15] } "
             "scale 0.8 rotate x*90",
}


class Ball:
    """A ball in the OpenCV camera frame (units: radii of the main ball)."""

    def __init__(self, center, radius=1.0, finish="mirror"):
        self.center = list(center)
        self.radius = radius
        self.finish = finish


def ball_for_pixel(f, cx, cy, u, v, distance_over_radius, radius=1.0):
    """A ball whose centre projects to pixel (u, v) at D = distance_over_radius * radius."""
    ray = ((u - cx) / f, (v - cy) / f, 1.0)
    n = math.sqrt(sum(x * x for x in ray))
    d = distance_over_radius * radius
    return Ball([d * x / n for x in ray], radius)


class Scene:
    """One photo: a camera, balls, an environment and optional objects.

    spec keys (all but width, height, focal_px, balls optional):
      width, height, focal_px
      balls: list of Ball (the first is the main one)
      hdri: path of an equirectangular HDR for the sky_sphere, turn_deg about +y
      background: "env" (the environment itself behind the ball), "wall"
        (a textured wall behind the ball, wall_pattern, wall_distance in radii
        behind the ball's centre), "plain" (a uniform wall, plain_level)
      stand: True for a post under the main ball
      orange: True for an orange beside the main ball (orange_offset in px-free units)
      lamp: True for a small bright lamp beside the ball
      ring_light: True for a ring light around the camera (a ring inside the ball)
      photographer: True for a dark body beside the camera
    """

    def __init__(self, name, spec):
        self.name = name
        self.spec = spec

    @property
    def principal(self):
        return ((self.spec["width"] - 1) / 2.0, (self.spec["height"] - 1) / 2.0)

    def pov(self):
        s = self.spec
        f, w, h = s["focal_px"], s["width"], s["height"]
        main = s["balls"][0]
        out = ["#version 3.7;",
               "global_settings { assumed_gamma 1.0 max_trace_level 12 }",
               "camera { perspective location <0,0,0> direction <0,0,%.10g> right <%d,0,0> "
               "up <0,%d,0> }" % (f, w, h)]
        if s.get("hdri"):
            out.append('sky_sphere { pigment { image_map { exr "%s" gamma 1.0 map_type 1 '
                       'interpolate 2 } } rotate y*%.6g }' % (s["hdri"], s.get("turn_deg", 0.0)))
        else:
            out.append("background { rgb %.6g }" % s.get("sky_level", 0.5))
        for b in s["balls"]:
            if b.finish == "grey":
                # A diffuse grey ball (not a mirror: no outline truth), lit
                # by the scene's light.
                out.append("sphere { %s, %.10g texture { pigment { rgb 0.45 } "
                           "finish { ambient 0 diffuse 0.85 emission 0.05 } } }" %
                           (_vec(_pov_point(b.center)), b.radius))
                continue
            fin, inter = (MIRROR, "") if b.finish == "mirror" else (CHROME, CHROME_INTERIOR)
            out.append("sphere { %s, %.10g texture { pigment { rgb 0 } %s } %s }" %
                       (_vec(_pov_point(b.center)), b.radius, fin, inter))
        c = main.center
        r = main.radius
        bg = s.get("background", "env")
        if bg in ("wall", "plain"):
            z = c[2] + s.get("wall_distance", 3.0) * r
            if bg == "wall":
                pig = WALL_PATTERNS[s.get("wall_pattern", "checker")]
                level = s.get("wall_level", 1.0)
                out.append("plane { z, %.10g texture { pigment { %s translate %s } "
                           "finish { ambient 0 diffuse 0 emission %.6g } } }" %
                           (z, pig, _vec((c[0], -c[1], 0.0)), level))
            else:
                out.append("plane { z, %.10g texture { pigment { rgb %.6g } "
                           "finish { ambient 0 diffuse 0 emission 1 } } }" %
                           (z, s.get("plain_level", 0.25)))
        if s.get("stand"):
            out.append("cylinder { %s, %s, %.6g texture { pigment { rgb <0.25,0.25,0.27> } "
                       "finish { ambient 0 diffuse 0 emission 0.6 } } }" %
                       (_vec(_pov_point((c[0], c[1] + 0.8 * r, c[2]))),
                        _vec(_pov_point((c[0], c[1] + 40 * r, c[2]))), 0.18 * r))
        if s.get("orange"):
            off = s.get("orange_offset", (2.3, 0.3, 0.5))
            oc = (c[0] + off[0] * r, c[1] + off[1] * r, c[2] + off[2] * r)
            out.append("sphere { %s, %.6g texture { pigment { rgb <1.0,0.45,0.05> } "
                       "normal { bumps 0.15 scale 0.03 } "
                       "finish { ambient 0 diffuse 0.9 emission 0.12 } } }" %
                       (_vec(_pov_point(oc)), 0.85 * r))
            # Lit from the camera's side, as a photographer's scene would be.
            out.append("light_source { %s rgb 1.2 }" % _vec(_pov_point((c[0] - 6 * r, c[1] - 8 * r,
                                                                        0.0))))
        if s.get("lamp"):
            off = s.get("lamp_offset", (-2.0, -1.5, 0.0))
            lc = (c[0] + off[0] * r, c[1] + off[1] * r, c[2] + off[2] * r)
            out.append("sphere { %s, %.6g texture { pigment { rgb <1,0.9,0.75> } "
                       "finish { ambient 0 diffuse 0 emission 60 } } }" %
                       (_vec(_pov_point(lc)), 0.12 * r))
        if s.get("ring_light"):
            # A ring light around the lens, facing the ball: a ring inside it.
            out.append("torus { %.6g, %.6g rotate x*90 texture { pigment { rgb 1 } "
                       "finish { ambient 0 diffuse 0 emission 30 } } translate <0,0,-0.05> }" %
                       (s.get("ring_radius", 0.6) * r, 0.04 * r))
        if s.get("light") or any(b.finish == "grey" for b in s["balls"]):
            out.append("light_source { %s rgb 1.5 }" % _vec(_pov_point((c[0] - 5 * r, c[1] - 7 * r,
                                                                        0.5 * c[2]))))
        if s.get("photographer"):
            out.append("box { <-0.8,-3.5,-1.2>, <0.8,1.2,-0.9> scale %.6g translate <%.6g,0,0> "
                       "texture { pigment { rgb 0.03 } finish { ambient 0 diffuse 0 "
                       "emission 1 } } }" % (r, 1.2 * r))
        return "\n".join(out) + "\n"

    def truth(self):
        """The truth in the project's scene format (mirrorball-synth-scene)."""
        s = self.spec
        f, w, h = s["focal_px"], s["width"], s["height"]
        cx, cy = self.principal
        balls = []
        for b in s["balls"]:
            if b.finish == "grey":
                continue  # not a mirror ball: nothing the detector should report
            d = math.sqrt(sum(x * x for x in b.center))
            el = sphere_outline(b.center, b.radius, f, cx, cy)
            balls.append({
                "center_in_cam": b.center,
                "radius": b.radius,
                "eps": b.radius / d,
                "distance_over_radius": d / b.radius,
                "off_axis_deg": math.degrees(math.acos(b.center[2] / d)),
                "angular_radius_deg": math.degrees(math.asin(b.radius / d)),
                "axis_in_cam": [x / d for x in b.center],
                "center_px": [f * b.center[0] / b.center[2] + cx,
                              f * b.center[1] / b.center[2] + cy],
                "outline_ellipse": el,
                "equivalent_radius_px": math.sqrt(el["semi_major_px"] * el["semi_minor_px"]),
                "in_frame_fraction": in_frame_fraction(el, w, h),
                "finish": b.finish,
                "reflectance": {"model": "constant", "value": 1.0},
            })
        t = {
            "format": "mirrorball-synth-scene",
            "version": 1,
            "generator": "POV-Ray 3.7 (tests/povray)",
            "image": {"width": w, "height": h},
            "camera": {"fx": f, "fy": f, "cx": cx, "cy": cy,
                       "distortion": [0.0, 0.0, 0.0, 0.0, 0.0],
                       "hfov_deg": math.degrees(2 * math.atan(w / 2.0 / f)),
                       "vfov_deg": math.degrees(2 * math.atan(h / 2.0 / f))},
            "ball": balls[0] if balls else None,
            "balls": balls,
            # No outline to find (no mirror ball, or one whose outline is
            # mostly outside the frame): the detector must refuse.
            "expect": "find" if any(b["in_frame_fraction"] >= 0.3 for b in balls) else "refuse",
            "scene": {k: v for k, v in s.items() if k not in ("balls",)},
        }
        return t


def write_truth(path, truth):
    with open(path, "w") as fp:
        json.dump(truth, fp, indent=1)
        fp.write("\n")
