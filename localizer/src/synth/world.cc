// Scene generation, ray casting (2-D uniform grid over the street plan, DDA traversal) and
// shading of the synthetic city.

#include "localizer/synth/world.h"

#include <algorithm>
#include <atomic>
#include <cmath>
#include <thread>

#include "texture.h"

namespace spheremap::localizer::synth {
namespace {

enum Material : uint8_t {
  kGround = 0, kFacade, kRoof, kSidewalk, kCarBody, kCarCabin, kPole, kTrunk, kCrown, kPedestrian,
};

struct Box {
  Eigen::Vector3f lo, hi;
  uint8_t material;
  uint32_t seed;
};
struct Cylinder {
  float cx, cy, r, z0, z1;
  uint8_t material;
  uint32_t seed;
};
struct Ball {
  Eigen::Vector3f c;
  float r;
  uint8_t material;
  uint32_t seed;
};

struct Hit {
  float t = 1e30f;
  Eigen::Vector3f n = Eigen::Vector3f::UnitZ();
  uint8_t material = kGround;
  uint32_t seed = 0;
  Eigen::Vector3f colour = Eigen::Vector3f::Zero();  // moving objects carry their own colour
  Eigen::Vector3f local = Eigen::Vector3f::Zero();   // object-frame hit point (boxes: relative to lo)
};

struct Ray {
  Eigen::Vector3f o, d, inv;
};

inline bool SlabBox(const Ray& r, const Eigen::Vector3f& lo, const Eigen::Vector3f& hi, float tmax, float* t_out,
                    int* axis_out) {
  float t0 = 1e-4f, t1 = tmax;
  int axis = -1;
  for (int a = 0; a < 3; ++a) {
    float ta = (lo[a] - r.o[a]) * r.inv[a], tb = (hi[a] - r.o[a]) * r.inv[a];
    if (ta > tb) std::swap(ta, tb);
    if (ta > t0) {
      t0 = ta;
      axis = a;
    }
    if (tb < t1) t1 = tb;
    if (t0 > t1) return false;
  }
  if (axis < 0) return false;  // origin inside the box: not rendered (cameras stay outside objects)
  *t_out = t0;
  *axis_out = axis;
  return true;
}

inline void HitBox(const Ray& r, const Box& b, Hit* h) {
  float t;
  int axis;
  if (!SlabBox(r, b.lo, b.hi, h->t, &t, &axis)) return;
  h->t = t;
  h->n = Eigen::Vector3f::Zero();
  h->n[axis] = r.d[axis] > 0 ? -1.f : 1.f;
  h->material = b.material;
  h->seed = b.seed;
  h->local = r.o + t * r.d - b.lo;
}

inline void HitCylinder(const Ray& r, const Cylinder& c, Hit* h) {
  const float ox = r.o.x() - c.cx, oy = r.o.y() - c.cy;
  const float a = r.d.x() * r.d.x() + r.d.y() * r.d.y();
  if (a > 1e-12f) {
    const float b = ox * r.d.x() + oy * r.d.y();
    const float cc = ox * ox + oy * oy - c.r * c.r;
    const float disc = b * b - a * cc;
    if (disc >= 0) {
      const float t = (-b - std::sqrt(disc)) / a;
      if (t > 1e-4f && t < h->t) {
        const float z = r.o.z() + t * r.d.z();
        if (z >= c.z0 && z <= c.z1) {
          h->t = t;
          h->n = Eigen::Vector3f(ox + t * r.d.x(), oy + t * r.d.y(), 0) / c.r;
          h->material = c.material;
          h->seed = c.seed;
          h->local = Eigen::Vector3f(std::atan2(h->n.y(), h->n.x()) * c.r, 0, z);
          return;
        }
      }
    }
  }
  if (r.d.z() < 0) {  // top cap
    const float t = (c.z1 - r.o.z()) / r.d.z();
    if (t > 1e-4f && t < h->t) {
      const float x = ox + t * r.d.x(), y = oy + t * r.d.y();
      if (x * x + y * y <= c.r * c.r) {
        h->t = t;
        h->n = Eigen::Vector3f::UnitZ();
        h->material = c.material;
        h->seed = c.seed;
        h->local = Eigen::Vector3f(x, y, c.z1);
      }
    }
  }
}

inline void HitBall(const Ray& r, const Ball& s, Hit* h) {
  const Eigen::Vector3f oc = r.o - s.c;
  const float b = oc.dot(r.d), c = oc.squaredNorm() - s.r * s.r;
  const float disc = b * b - c;
  if (disc < 0) return;
  const float t = -b - std::sqrt(disc);
  if (t > 1e-4f && t < h->t) {
    h->t = t;
    h->n = (oc + t * r.d) / s.r;
    h->material = s.material;
    h->seed = s.seed;
    h->local = r.o + t * r.d;
  }
}

}  // namespace

struct World::Scene {
  std::vector<Box> boxes;
  std::vector<Cylinder> cylinders;
  std::vector<Ball> balls;
  // Uniform grid over x-y: cell (i, j) lists primitive refs (kind << 28 | index) in CSR form.
  float gx0 = 0, gy0 = 0, cell = 10;
  int nx = 0, ny = 0;
  float max_height = 0;
  std::vector<uint32_t> cell_start, refs;

  void AddBox(const Eigen::Vector3f& lo, const Eigen::Vector3f& hi, uint8_t m, uint32_t seed) {
    boxes.push_back({lo, hi, m, seed});
  }
  void BuildGrid();
  void TraceStatic(const Ray& r, Hit* h) const;
};

void World::Scene::BuildGrid() {
  float x0 = 1e30f, y0 = 1e30f, x1 = -1e30f, y1 = -1e30f;
  auto extend = [&](float a0, float b0, float a1, float b1, float top) {
    x0 = std::min(x0, a0);
    y0 = std::min(y0, b0);
    x1 = std::max(x1, a1);
    y1 = std::max(y1, b1);
    max_height = std::max(max_height, top);
  };
  for (const Box& b : boxes) extend(b.lo.x(), b.lo.y(), b.hi.x(), b.hi.y(), b.hi.z());
  for (const Cylinder& c : cylinders) extend(c.cx - c.r, c.cy - c.r, c.cx + c.r, c.cy + c.r, c.z1);
  for (const Ball& s : balls) extend(s.c.x() - s.r, s.c.y() - s.r, s.c.x() + s.r, s.c.y() + s.r, s.c.z() + s.r);
  gx0 = x0 - 1;
  gy0 = y0 - 1;
  nx = static_cast<int>(std::ceil((x1 - gx0 + 1) / cell));
  ny = static_cast<int>(std::ceil((y1 - gy0 + 1) / cell));
  std::vector<std::vector<uint32_t>> cells(size_t(nx) * ny);
  auto insert = [&](float a0, float b0, float a1, float b1, uint32_t ref) {
    const int i0 = std::max(0, int((a0 - gx0) / cell)), i1 = std::min(nx - 1, int((a1 - gx0) / cell));
    const int j0 = std::max(0, int((b0 - gy0) / cell)), j1 = std::min(ny - 1, int((b1 - gy0) / cell));
    for (int j = j0; j <= j1; ++j)
      for (int i = i0; i <= i1; ++i) cells[size_t(j) * nx + i].push_back(ref);
  };
  for (uint32_t k = 0; k < boxes.size(); ++k) insert(boxes[k].lo.x(), boxes[k].lo.y(), boxes[k].hi.x(), boxes[k].hi.y(), k);
  for (uint32_t k = 0; k < cylinders.size(); ++k) {
    const Cylinder& c = cylinders[k];
    insert(c.cx - c.r, c.cy - c.r, c.cx + c.r, c.cy + c.r, (1u << 28) | k);
  }
  for (uint32_t k = 0; k < balls.size(); ++k) {
    const Ball& s = balls[k];
    insert(s.c.x() - s.r, s.c.y() - s.r, s.c.x() + s.r, s.c.y() + s.r, (2u << 28) | k);
  }
  cell_start.assign(cells.size() + 1, 0);
  for (size_t i = 0; i < cells.size(); ++i) cell_start[i + 1] = cell_start[i] + cells[i].size();
  refs.reserve(cell_start.back());
  for (const auto& c : cells) refs.insert(refs.end(), c.begin(), c.end());
}

void World::Scene::TraceStatic(const Ray& r, Hit* h) const {
  // Ground plane.
  if (r.d.z() < 0) {
    const float t = -r.o.z() / r.d.z();
    if (t > 0 && t < h->t) {
      h->t = t;
      h->n = Eigen::Vector3f::UnitZ();
      h->material = kGround;
      h->local = r.o + t * r.d;
    }
  }
  // Clip the ray to the grid's x-y extent.
  float t0 = 0, t1 = h->t;
  const float bx0 = gx0, bx1 = gx0 + nx * cell, by0 = gy0, by1 = gy0 + ny * cell;
  for (int a = 0; a < 2; ++a) {
    const float lo = a == 0 ? bx0 : by0, hi = a == 0 ? bx1 : by1;
    float ta = (lo - r.o[a]) * r.inv[a], tb = (hi - r.o[a]) * r.inv[a];
    if (ta > tb) std::swap(ta, tb);
    t0 = std::max(t0, ta);
    t1 = std::min(t1, tb);
  }
  if (t0 > t1) return;
  // The part of the ray above every object cannot hit anything.
  if (r.d.z() > 0) t1 = std::min(t1, (max_height - r.o.z()) * r.inv.z());
  if (r.o.z() > max_height && r.d.z() >= 0) return;
  if (r.o.z() > max_height) t0 = std::max(t0, (max_height - r.o.z()) * r.inv.z());
  if (t0 > t1) return;
  const Eigen::Vector3f p = r.o + t0 * r.d;
  int i = std::clamp(int((p.x() - gx0) / cell), 0, nx - 1), j = std::clamp(int((p.y() - gy0) / cell), 0, ny - 1);
  const int si = r.d.x() > 0 ? 1 : -1, sj = r.d.y() > 0 ? 1 : -1;
  const float dtx = std::abs(cell * r.inv.x()), dty = std::abs(cell * r.inv.y());
  float tx = ((gx0 + (i + (si > 0 ? 1 : 0)) * cell) - r.o.x()) * r.inv.x();
  float ty = ((gy0 + (j + (sj > 0 ? 1 : 0)) * cell) - r.o.y()) * r.inv.y();
  if (!std::isfinite(tx)) tx = 1e30f;
  if (!std::isfinite(ty)) ty = 1e30f;
  while (true) {
    const size_t c = size_t(j) * nx + i;
    for (uint32_t k = cell_start[c]; k < cell_start[c + 1]; ++k) {
      const uint32_t ref = refs[k], idx = ref & 0x0fffffffu;
      switch (ref >> 28) {
        case 0: HitBox(r, boxes[idx], h); break;
        case 1: HitCylinder(r, cylinders[idx], h); break;
        default: HitBall(r, balls[idx], h); break;
      }
    }
    const float t_exit = std::min(tx, ty);
    if (h->t <= t_exit || t_exit > t1) return;
    if (tx < ty) {
      i += si;
      tx += dtx;
      if (i < 0 || i >= nx) return;
    } else {
      j += sj;
      ty += dty;
      if (j < 0 || j >= ny) return;
    }
  }
}

namespace {

// Moving car geometry in its own frame (x forward, y left, z up): body and cabin boxes.
constexpr float kCarLen = 4.4f, kCarWid = 1.8f;

void HitMovingCar(const Ray& r, const Eigen::Vector2f& c, float heading, const Eigen::Vector3f& colour, uint32_t seed,
                  Hit* h) {
  // Quick reject against the bounding circle.
  const float ox = r.o.x() - c.x(), oy = r.o.y() - c.y();
  const float b = ox * r.d.x() + oy * r.d.y();
  const float dxy2 = r.d.x() * r.d.x() + r.d.y() * r.d.y();
  const float closest2 = ox * ox + oy * oy - (dxy2 > 1e-12f ? b * b / dxy2 : 0.f);
  if (closest2 > 6.f) return;
  const float cs = std::cos(heading), sn = std::sin(heading);
  Ray l;
  l.o = Eigen::Vector3f(cs * ox + sn * oy, -sn * ox + cs * oy, r.o.z());
  l.d = Eigen::Vector3f(cs * r.d.x() + sn * r.d.y(), -sn * r.d.x() + cs * r.d.y(), r.d.z());
  l.inv = l.d.cwiseInverse();
  const Eigen::Vector3f body_lo(-kCarLen / 2, -kCarWid / 2, 0.25f), body_hi(kCarLen / 2, kCarWid / 2, 1.0f);
  const Eigen::Vector3f cab_lo(-1.3f, -0.78f, 1.0f), cab_hi(1.0f, 0.78f, 1.5f);
  for (int part = 0; part < 2; ++part) {
    float t;
    int axis;
    if (SlabBox(l, part ? cab_lo : body_lo, part ? cab_hi : body_hi, h->t, &t, &axis)) {
      Eigen::Vector3f nl = Eigen::Vector3f::Zero();
      nl[axis] = l.d[axis] > 0 ? -1.f : 1.f;
      h->t = t;
      h->n = Eigen::Vector3f(cs * nl.x() - sn * nl.y(), sn * nl.x() + cs * nl.y(), nl.z());
      h->material = part ? kCarCabin : kCarBody;
      h->colour = colour;
      h->seed = seed;
      h->local = l.o + t * l.d;
    }
  }
}

Eigen::Vector3f FacadeAlbedo(const Hit& h, float fw) {
  Rng rng(h.seed);
  const bool brick = rng.Uniform() < 0.6;
  Eigen::Vector3f base = brick ? Eigen::Vector3f(0.50f + 0.15f * rng.Uniform(), 0.22f + 0.1f * rng.Uniform(), 0.15f + 0.06f * rng.Uniform())
                               : Eigen::Vector3f(0.6f + 0.3f * rng.Uniform(), 0.55f + 0.3f * rng.Uniform(), 0.45f + 0.3f * rng.Uniform());
  const float floor_h = 3.0f + 0.6f * rng.Uniform();
  const float spacing = 2.6f + 1.2f * rng.Uniform();
  const float win_w = 1.0f + 0.5f * rng.Uniform(), win_h = 1.4f + 0.5f * rng.Uniform();
  const float s_off = rng.Uniform() * spacing;
  // Along-wall coordinate: the horizontal axis of the face.
  const float s = std::abs(h.n.x()) > 0.5f ? h.local.y() : h.local.x();
  const float z = h.local.z();
  Eigen::Vector3f wall = base;
  if (brick) {
    const float row = std::floor(z / 0.075f);
    const float shift = (static_cast<int>(row) & 1) ? 0.125f : 0.f;
    const float mortar_r = FilteredPulse(z, 0.075f, 0.16f, fw);
    const float mortar_c = FilteredPulse(s + shift, 0.25f, 0.05f, fw);
    const float mortar = 1.f - (1.f - mortar_r) * (1.f - mortar_c);
    const float var = (Hash01(int(std::floor((s + shift) / 0.25f)), int(row), h.seed) - 0.5f) * 0.25f *
                      OctaveWeight(0.25f, fw);
    wall = Lerp(base * (1.f + var), Eigen::Vector3f(0.72f, 0.70f, 0.66f), mortar);
  } else {
    wall *= 1.f + 0.5f * Fbm(s, z, h.seed, 0.6f, 4, fw);
  }
  wall *= 1.f + 0.6f * Fbm(s, z, h.seed + 7, 4.0f, 2, fw);  // weathering
  // Windows and frames.
  const float ground_floor = floor_h + 0.6f;
  float win, frame;
  if (z < ground_floor) {
    const float sw = 4.2f;
    win = FilteredPulse(s - s_off, sw, 2.6f / sw, fw) * FilteredPulse(z - 0.5f, 100.f, 2.4f / 100.f, fw);
    frame = FilteredPulse(s - s_off + 0.1f, sw, 2.8f / sw, fw) * FilteredPulse(z - 0.4f, 100.f, 2.6f / 100.f, fw);
  } else {
    const float zf = z - ground_floor;
    win = FilteredPulse(s - s_off, spacing, win_w / spacing, fw) * FilteredPulse(zf - 0.9f, floor_h, win_h / floor_h, fw);
    frame = FilteredPulse(s - s_off + 0.09f, spacing, (win_w + 0.18f) / spacing, fw) *
            FilteredPulse(zf - 0.81f, floor_h, (win_h + 0.18f) / floor_h, fw);
  }
  const int wi = int(std::floor((s - s_off) / spacing)), wj = int(std::floor(z / floor_h));
  const float refl = 0.08f + 0.22f * Hash01(wi, wj, h.seed + 3);
  const Eigen::Vector3f glass(refl * 0.8f, refl * 0.9f, refl * 1.1f);
  Eigen::Vector3f out = Lerp(wall, Eigen::Vector3f(0.85f, 0.85f, 0.82f), std::max(0.f, frame - win));
  return Lerp(out, glass, win);
}

Eigen::Vector3f GroundAlbedo(const Hit& h, float fw, float pitch, float half_road) {
  const float x = h.local.x(), y = h.local.y();
  // Street-local coordinates: lateral offset from the nearest x- and y-street centrelines.
  const float dy = y - std::round(y / pitch) * pitch, dx = x - std::round(x / pitch) * pitch;
  const bool on_x_street = std::abs(dy) < half_road, on_y_street = std::abs(dx) < half_road;
  float g = 0.30f + Fbm(x, y, 11, 3.0f, 6, fw) * 0.35f + Fbm(x, y, 12, 0.12f, 2, fw) * 0.5f;
  Eigen::Vector3f asphalt(g, g, g * 1.03f);
  if (!on_x_street && !on_y_street) return Eigen::Vector3f(0.25f, 0.35f, 0.18f) * (1.f + Fbm(x, y, 5, 1.f, 4, fw));
  float paint = 0;
  auto lines = [&](float lat, float along) {
    const float a = std::abs(lat);
    float p = 0;
    // Double centre line, solid.
    p += FilteredPulse(a - 0.1f, 100.f, 0.15f / 100.f, fw);
    // Lane dashes at 3.5 m: 3 m painted, 6 m gap.
    p += FilteredPulse(a - 3.425f, 100.f, 0.15f / 100.f, fw) * FilteredPulse(along, 9.f, 1.f / 3.f, fw);
    // Parking edge at 5.0 m, solid.
    p += FilteredPulse(a - 4.95f, 100.f, 0.12f / 100.f, fw);
    return std::min(p, 1.f);
  };
  if (on_x_street && on_y_street) {
    // Intersection: zebra crossings just outside the junction box.
    const float ax = std::abs(dx), ay = std::abs(dy);
    if (ax > half_road - 3.5f && ax < half_road - 0.5f) paint = FilteredPulse(y, 1.0f, 0.5f, fw);
    if (ay > half_road - 3.5f && ay < half_road - 0.5f) paint = std::max(paint, FilteredPulse(x, 1.0f, 0.5f, fw));
  } else if (on_x_street) {
    paint = lines(dy, x);
  } else {
    paint = lines(dx, y);
  }
  return Lerp(asphalt, Eigen::Vector3f(0.85f, 0.85f, 0.8f), paint * 0.9f);
}

// Paint of a parked car (static boxes carry no colour of their own).
Eigen::Vector3f CarPaint(const Hit& h) {
  if (h.colour.squaredNorm() > 0) return h.colour;
  Rng rng(h.seed * 31u + 7u);
  return {float(rng.Uniform(0.1, 0.85)), float(rng.Uniform(0.1, 0.85)), float(rng.Uniform(0.1, 0.85))};
}

Eigen::Vector3f Albedo(const Hit& h, float fw, float pitch, float half_road) {
  switch (h.material) {
    case kGround: return GroundAlbedo(h, fw, pitch, half_road);
    case kFacade:
      if (h.n.z() > 0.5f) {
        const float g = 0.35f + Fbm(h.local.x(), h.local.y(), h.seed, 1.0f, 4, fw) * 0.4f;
        return {g, g * 0.97f, g * 0.95f};
      }
      return FacadeAlbedo(h, fw);
    case kSidewalk: {
      const Eigen::Vector3f p = h.local;
      if (h.n.z() < 0.5f) return Eigen::Vector3f(0.62f, 0.62f, 0.6f) * (1.f + Fbm(p.x() + p.y(), p.z(), 3, 0.3f, 3, fw));
      const float joints = 1.f - (1.f - FilteredPulse(p.x(), 0.6f, 0.04f, fw)) * (1.f - FilteredPulse(p.y(), 0.6f, 0.04f, fw));
      const float var = (Hash01(int(std::floor(p.x() / 0.6f)), int(std::floor(p.y() / 0.6f)), 21) - 0.5f) * 0.2f *
                        OctaveWeight(0.6f, fw);
      const Eigen::Vector3f slab = Eigen::Vector3f(0.58f, 0.55f, 0.5f) * (1.f + var + Fbm(p.x(), p.y(), 4, 2.f, 3, fw));
      return Lerp(slab, Eigen::Vector3f(0.35f, 0.34f, 0.32f), joints);
    }
    case kCarBody: {
      const float stripe = FilteredPulse(h.local.z() - 0.55f, 10.f, 0.05f / 10.f, fw);
      return Lerp(CarPaint(h), Eigen::Vector3f(0.1f, 0.1f, 0.1f), stripe);
    }
    case kCarCabin: return h.n.z() > 0.5f ? CarPaint(h) : Eigen::Vector3f(0.12f, 0.14f, 0.17f);
    case kPole: return Eigen::Vector3f(0.38f, 0.4f, 0.42f) * (1.f + Fbm(h.local.x(), h.local.z(), 8, 0.5f, 2, fw));
    case kTrunk: return Eigen::Vector3f(0.3f, 0.2f, 0.12f) * (1.f + Fbm(h.local.x() * 3.f, h.local.z(), 9, 0.2f, 3, fw));
    case kCrown: {
      const Eigen::Vector3f p = h.local;
      const float n = Fbm(p.x() + 0.7f * p.z(), p.y() - 0.5f * p.z(), h.seed, 0.8f, 5, fw);
      return Eigen::Vector3f(0.18f, 0.33f, 0.1f) * (1.f + 1.4f * n);
    }
    case kPedestrian: return h.local.z() > 1.5f ? Eigen::Vector3f(0.8f, 0.6f, 0.5f) : h.colour;
    default: return {0.5f, 0.5f, 0.5f};
  }
}

}  // namespace

World::World(const WorldOptions& o) : options_(o), scene_(std::make_unique<Scene>()) {}
World::~World() = default;
size_t World::primitive_count() const {
  return scene_->boxes.size() + scene_->cylinders.size() + scene_->balls.size();
}

std::shared_ptr<const World> World::Generate(const WorldOptions& o) {
  std::shared_ptr<World> w(new World(o));
  Scene& sc = *w->scene_;
  Rng rng(o.seed);
  const double B = o.block_pitch, half_street = o.street_width / 2, kerb = 7.0;  // kerb at 7 m from centre
  const int nx = o.route_blocks_x, ny = o.route_blocks_y;
  w->route_ = Route::Loop({{0, 0}, {nx * B, 0}, {nx * B, ny * B}, {0, ny * B}}, o.fillet_radius);
  uint32_t seed = o.seed * 7919u;
  for (int bi = -1; bi <= nx; ++bi) {
    for (int bj = -1; bj <= ny; ++bj) {
      const float x0 = float(bi * B + kerb), x1 = float((bi + 1) * B - kerb);
      const float y0 = float(bj * B + kerb), y1 = float((bj + 1) * B - kerb);
      // Sidewalk platform (its sides are the kerbs).
      sc.AddBox({x0, y0, 0.f}, {x1, y1, 0.15f}, kSidewalk, ++seed);
      // Buildings: the lot inside the sidewalk split into a grid of 2-3 x 2-3 buildings.
      const float side = float(half_street - kerb);  // sidewalk width beyond the kerb
      const float bx0 = x0 + side, bx1 = x1 - side, by0 = y0 + side, by1 = y1 - side;
      const int kx = rng.Int(2, 3), ky = rng.Int(2, 3);
      for (int a = 0; a < kx; ++a) {
        for (int b = 0; b < ky; ++b) {
          if (rng.Uniform() < 0.08) continue;  // an empty lot now and then: long views
          const float lx0 = bx0 + (bx1 - bx0) * a / kx, lx1 = bx0 + (bx1 - bx0) * (a + 1) / kx;
          const float ly0 = by0 + (by1 - by0) * b / ky, ly1 = by0 + (by1 - by0) * (b + 1) / ky;
          const float inset = float(rng.Uniform(0, 1.5));
          const float h = float(rng.Uniform(7, 28));
          sc.AddBox({lx0 + (a == 0 ? inset : 0.f), ly0 + (b == 0 ? inset : 0.f), 0.15f},
                    {lx1 - (a == kx - 1 ? inset : 0.f), ly1 - (b == ky - 1 ? inset : 0.f), h}, kFacade, ++seed);
        }
      }
      // Street furniture along the four kerbs, away from the junctions.
      for (int edge = 0; edge < 4; ++edge) {
        const bool along_x = edge < 2;
        const float fixed = edge == 0 ? y0 : edge == 1 ? y1 : edge == 2 ? x0 : x1;
        const float inward = (edge == 0 || edge == 2) ? 1.f : -1.f;
        const float a0 = (along_x ? x0 : y0) + 6.f, a1 = (along_x ? x1 : y1) - 6.f;
        auto at = [&](float along, float in) {
          return along_x ? Eigen::Vector2f(along, fixed + inward * in) : Eigen::Vector2f(fixed + inward * in, along);
        };
        const float pole_phase = float(rng.Uniform(0, 8));
        for (float s = a0 + pole_phase; s < a1; s += 22.f) {
          const Eigen::Vector2f p = at(s, 0.6f);
          sc.cylinders.push_back({p.x(), p.y(), 0.11f, 0.15f, 6.5f, kPole, ++seed});
        }
        if (rng.Uniform() < 0.75) {
          for (float s = a0 + 5.f + float(rng.Uniform(0, 4)); s < a1; s += float(rng.Uniform(9, 15))) {
            const Eigen::Vector2f p = at(s, 1.6f);
            const float trunk_h = float(rng.Uniform(2.2, 3.2)), crown = float(rng.Uniform(1.4, 2.3));
            sc.cylinders.push_back({p.x(), p.y(), 0.16f, 0.15f, trunk_h + crown * 0.5f, kTrunk, ++seed});
            sc.balls.push_back({Eigen::Vector3f(p.x(), p.y(), trunk_h + crown), crown, kCrown, ++seed});
          }
        }
        // Parked cars in the parking strip beyond the kerb (on the carriageway side).
        for (float s = a0 + float(rng.Uniform(0, 6)); s < a1 - 5.f; s += float(rng.Uniform(6, 16))) {
          if (rng.Uniform() < 0.4) continue;
          const Eigen::Vector2f c = at(s, -1.1f);
          const float hl = 2.2f, hw = 0.9f;
          const Eigen::Vector2f ext = along_x ? Eigen::Vector2f(hl, hw) : Eigen::Vector2f(hw, hl);
          const uint32_t cs = ++seed;
          sc.AddBox({c.x() - ext.x(), c.y() - ext.y(), 0.25f}, {c.x() + ext.x(), c.y() + ext.y(), 1.0f}, kCarBody, cs);
          const Eigen::Vector2f cab = along_x ? Eigen::Vector2f(1.15f, 0.78f) : Eigen::Vector2f(0.78f, 1.15f);
          sc.AddBox({c.x() - cab.x(), c.y() - cab.y(), 1.0f}, {c.x() + cab.x(), c.y() + cab.y(), 1.5f}, kCarCabin, cs);
        }
      }
    }
  }
  sc.BuildGrid();
  return w;
}

Pose World::CameraPose(const Eigen::Vector3d& position, double heading) {
  return LevelCameraPose(position, heading);
}

Pose World::VehiclePose(double s, double offset, double height, double yaw) const {
  const RouteSample r = route_.At(s);
  const Eigen::Vector2d p = r.position + offset * r.right();
  return CameraPose(Eigen::Vector3d(p.x(), p.y(), height), r.heading + yaw);
}

namespace {
struct Dynamic {
  std::vector<std::pair<Eigen::Vector2f, float>> cars;  // centre, heading
  std::vector<Eigen::Vector3f> car_colours;
  std::vector<Cylinder> people;
};

Dynamic PlaceDynamic(const World& w, const RenderOptions& o) {
  Dynamic d;
  if (!o.traffic) return d;
  for (const MovingCar& c : o.traffic->cars) {
    const double s = c.s0 + c.speed * o.time;
    const RouteSample r = w.route().At(s);
    const Eigen::Vector2d p = r.position + c.offset * r.right();
    d.cars.push_back({p.cast<float>(), float(r.heading + (c.speed < 0 ? M_PI : 0.0))});
    d.car_colours.push_back(c.colour);
  }
  uint32_t seed = 90001;
  for (const Pedestrian& p : o.traffic->pedestrians) {
    const double len = (p.b - p.a).norm();
    double u = len > 0 ? std::fmod(p.phase + p.speed * o.time, 2 * len) : 0;
    if (u < 0) u += 2 * len;
    const double f = len > 0 ? (u < len ? u / len : 2 - u / len) : 0;
    const Eigen::Vector2d q = p.a + f * (p.b - p.a);
    Cylinder c{float(q.x()), float(q.y()), 0.28f, 0.15f, 1.75f, kPedestrian, ++seed};
    d.people.push_back(c);
  }
  return d;
}

Eigen::Vector3f Sky(const Eigen::Vector3f& d) {
  const float e = std::max(0.f, d.z());
  return Lerp(Eigen::Vector3f(0.78f, 0.84f, 0.9f), Eigen::Vector3f(0.35f, 0.52f, 0.82f), std::sqrt(e));
}
}  // namespace

double World::Cast(const Eigen::Vector3d& origin, const Eigen::Vector3d& direction, const RenderOptions& o) const {
  const Dynamic dyn = PlaceDynamic(*this, o);
  Ray r;
  r.o = origin.cast<float>();
  r.d = direction.normalized().cast<float>();
  r.inv = r.d.cwiseInverse();
  Hit h;
  h.t = float(o.max_range);
  scene_->TraceStatic(r, &h);
  for (size_t k = 0; k < dyn.cars.size(); ++k) HitMovingCar(r, dyn.cars[k].first, dyn.cars[k].second, dyn.car_colours[k], 5, &h);
  for (const Cylinder& c : dyn.people) HitCylinder(r, c, &h);
  return h.t < o.max_range ? double(h.t) : -1.0;
}

Rendered World::Render(const Pose& T_world_camera, const CameraModel& cam, const RenderOptions& o) const {
  Rendered out;
  out.rgb = ImageU8(cam.width, cam.height, 3);
  out.depth = ImageF(cam.width, cam.height, 1);
  const Dynamic dyn = PlaceDynamic(*this, o);
  const Eigen::Matrix3f R = T_world_camera.rotation.toRotationMatrix().cast<float>();
  const Eigen::Vector3f origin = T_world_camera.translation.cast<float>();
  const Lighting& L = o.lighting;
  const double az = L.sun_azimuth_deg * M_PI / 180, el = L.sun_elevation_deg * M_PI / 180;
  const Eigen::Vector3f sun(float(std::cos(el) * std::cos(az)), float(std::cos(el) * std::sin(az)), float(std::sin(el)));
  const float pixel_angle = cam.kind == CameraKind::kEquirectangular ? float(M_PI / cam.height) : float(1.0 / cam.fx);
  const float pitch = float(options_.block_pitch), half_road = 7.0f;
  const bool sphere = cam.kind == CameraKind::kEquirectangular;
  const int threads = std::max(1, o.threads);
  std::atomic<int> next_row{0};
  auto work = [&]() {
    for (int v = next_row++; v < cam.height; v = next_row++) {
      Rng noise(uint64_t(o.noise_seed) * 1000003ull + uint64_t(v));
      for (int u = 0; u < cam.width; ++u) {
        const Eigen::Vector3f ray_cam = cam.Ray(u, v).cast<float>();
        Ray r;
        r.o = origin;
        r.d = R * ray_cam;
        r.inv = r.d.cwiseInverse();
        Hit h;
        h.t = float(o.max_range);
        scene_->TraceStatic(r, &h);
        for (size_t k = 0; k < dyn.cars.size(); ++k) {
          HitMovingCar(r, dyn.cars[k].first, dyn.cars[k].second, dyn.car_colours[k], 5, &h);
        }
        for (const Cylinder& c : dyn.people) HitCylinder(r, c, &h);
        Eigen::Vector3f colour;
        float depth = 0;
        if (h.t < o.max_range) {
          const float cosi = std::max(0.2f, std::abs(h.n.dot(r.d)));
          const float fw = h.t * pixel_angle / cosi;
          const Eigen::Vector3f p = r.o + h.t * r.d;
          if (h.material == kGround) h.local = p;
          const Eigen::Vector3f albedo = Albedo(h, fw, pitch, half_road);
          float direct = std::max(0.f, h.n.dot(sun));
          if (L.cloud_shadow > 0) {
            const float c = ValueNoise((p.x() + float(L.cloud_offset.x())) / 45.f, (p.y() + float(L.cloud_offset.y())) / 45.f, 77);
            direct *= 1.f - float(L.cloud_shadow) * Smooth(std::clamp((c - 0.4f) * 4.f, 0.f, 1.f));
          }
          colour = albedo * (float(L.ambient) + (1.f - float(L.ambient)) * 1.6f * direct);
          depth = sphere ? h.t : h.t * ray_cam.z();
          if (o.inverse_depth_noise_sigma > 0) {
            const double inv = 1.0 / depth + o.inverse_depth_noise_sigma * noise.Normal();
            depth = inv > 1e-6 ? float(1.0 / inv) : 0.f;
          }
        } else {
          colour = Sky(r.d);
        }
        uint8_t* px = &out.rgb.data[(size_t(v) * cam.width + u) * 3];
        for (int k = 0; k < 3; ++k) {
          double val = double(colour[k]) * 255.0 * L.gain + L.bias;
          if (o.intensity_noise_sigma > 0) val += o.intensity_noise_sigma * noise.Normal();
          px[k] = uint8_t(std::clamp(std::lround(val), 0L, 255L));
        }
        out.depth.data[size_t(v) * cam.width + u] = depth;
      }
    }
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(work);
  work();
  for (auto& t : pool) t.join();
  return out;
}

}  // namespace spheremap::localizer::synth
