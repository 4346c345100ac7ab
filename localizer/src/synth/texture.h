#pragma once
// Procedural textures of the synthetic world (internal). Every pattern is box-filtered over the
// pixel footprint `fw` (metres on the surface) so that distant surfaces average their detail
// instead of aliasing: photometric registration then sees a stable image at every distance.

#include <cmath>
#include <cstdint>

#include <Eigen/Core>

namespace spheremap::localizer::synth {

// Deterministic 64-bit generator (SplitMix64): same city on every platform and compiler.
class Rng {
 public:
  explicit Rng(uint64_t seed) : s_(seed * 0x9E3779B97F4A7C15ull + 0x1234567ull) {}
  uint64_t Next() {
    uint64_t z = (s_ += 0x9E3779B97F4A7C15ull);
    z = (z ^ (z >> 30)) * 0xBF58476D1CE4E5B9ull;
    z = (z ^ (z >> 27)) * 0x94D049BB133111EBull;
    return z ^ (z >> 31);
  }
  double Uniform(double a = 0, double b = 1) { return a + (b - a) * (Next() >> 11) * (1.0 / 9007199254740992.0); }
  int Int(int a, int b) { return a + static_cast<int>(Next() % uint64_t(b - a + 1)); }
  double Normal() {
    const double u1 = std::max(Uniform(), 1e-300), u2 = Uniform();
    return std::sqrt(-2 * std::log(u1)) * std::cos(2 * M_PI * u2);
  }

 private:
  uint64_t s_;
};

inline uint32_t Hash3(int32_t x, int32_t y, uint32_t seed) {
  uint32_t h = static_cast<uint32_t>(x) * 0x8da6b343u ^ static_cast<uint32_t>(y) * 0xd8163841u ^ seed * 0xcb1ab31fu;
  h ^= h >> 16;
  h *= 0x7feb352du;
  h ^= h >> 15;
  h *= 0x846ca68bu;
  h ^= h >> 16;
  return h;
}
inline float Hash01(int32_t x, int32_t y, uint32_t seed) { return (Hash3(x, y, seed) >> 8) * (1.0f / 16777216.0f); }

inline float Smooth(float t) { return t * t * (3.f - 2.f * t); }

// Value noise in [0, 1], lattice spacing 1.
inline float ValueNoise(float x, float y, uint32_t seed) {
  const float fx = std::floor(x), fy = std::floor(y);
  const int32_t ix = static_cast<int32_t>(fx), iy = static_cast<int32_t>(fy);
  const float tx = Smooth(x - fx), ty = Smooth(y - fy);
  const float a = Hash01(ix, iy, seed), b = Hash01(ix + 1, iy, seed);
  const float c = Hash01(ix, iy + 1, seed), d = Hash01(ix + 1, iy + 1, seed);
  return (a + (b - a) * tx) + ((c + (d - c) * tx) - (a + (b - a) * tx)) * ty;
}

// Octave weight: 1 while the footprint is small against the wavelength, 0 once it passes it.
inline float OctaveWeight(float wavelength, float fw) {
  const float r = fw / wavelength;
  return r <= 0.25f ? 1.f : (r >= 0.75f ? 0.f : 1.f - (r - 0.25f) * 2.f);
}

// Sum of `octaves` octaves from `wavelength` down (halving), zero mean, amplitude ~0.5.
inline float Fbm(float x, float y, uint32_t seed, float wavelength, int octaves, float fw) {
  float sum = 0, amp = 0.5f;
  for (int o = 0; o < octaves; ++o) {
    const float w = OctaveWeight(wavelength, fw);
    if (w <= 0.f) break;
    sum += amp * w * (ValueNoise(x / wavelength, y / wavelength, seed + 977u * o) - 0.5f);
    wavelength *= 0.5f;
    amp *= 0.5f;
  }
  return sum;
}

// Fraction of [x - fw/2, x + fw/2] where frac(x / period) < duty (box-filtered pulse train).
inline float FilteredPulse(float x, float period, float duty, float fw) {
  const float u = x / period, w = fw / period;
  if (w < 1e-3f) return (u - std::floor(u)) < duty ? 1.f : 0.f;
  if (w > 4.f) return duty;
  auto integral = [duty](float t) {
    const float f = std::floor(t);
    return f * duty + std::min(t - f, duty);
  };
  return (integral(u + 0.5f * w) - integral(u - 0.5f * w)) / w;
}

inline Eigen::Vector3f Lerp(const Eigen::Vector3f& a, const Eigen::Vector3f& b, float t) { return a + (b - a) * t; }

}  // namespace spheremap::localizer::synth
