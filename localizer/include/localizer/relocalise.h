#pragma once
// Initialisation and recovery from tracking failure (Meilland et al. 2015, 5.4): with no usable
// prior, the current image is registered against every candidate sphere at the coarsest pyramid
// level only (the paper: < 30 ms per sphere), from several headings for a camera that may look any
// way; the best-scoring candidate (lowest residual MAD among those that did not fail) is then
// refined at full resolution. Learned place recognition (issue 6) shortens the candidate list;
// this is the brute-force step it verifies with.

#include <vector>

#include "localizer/registration.h"

namespace spheremap::localizer {

struct RelocaliseCandidate {
  const RegistrationReference* reference = nullptr;  // not owned
  SE3d T_world_ref;
  // Yaws to start from (R_ref_cur = rotation by yaw about the reference's y axis, as
  // places::ViewRotation), e.g. from place recognition; empty: the `headings` sweep.
  std::vector<double> yaws;
  // Where the camera starts in the reference frame (metres), e.g. the place recognition's
  // viewpoint (another lane, a lower camera than the sphere's); the `offsets` are about it.
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
};

struct RelocaliseOptions {
  RegistrationOptions coarse = [] {
    RegistrationOptions o;
    o.iterations = {0, 0, 10, 15};  // coarsest levels only
    o.min_valid_points = 30;        // a coarse level holds few points
    // The query is seen under other light than the map (measured on the 1,022-sphere city: with
    // the brightness model at both stages 24% -> 35% of the queries relocalised).
    o.affine_brightness = true;
    return o;
  }();
  // The refinement continues from the coarse pose below the coarsest level.
  RegistrationOptions fine = [] {
    RegistrationOptions o;
    o.iterations = {20, 10, 15, 0};
    o.rotation_iterations = 0;
    o.affine_brightness = true;
    return o;
  }();
  // Headings tried about the reference's vertical axis (sphere frame y, down) for a candidate
  // without yaws. Default 8 (45 deg).
  int headings = 8;
  // A candidate whose coarse registration kept fewer points than this is not scored. Default 100.
  size_t min_points = 100;
  // Camera positions about each candidate's start position (reference frame, metres) tried, at
  // the best heading, for the
  // `offset_candidates` best-scoring candidates after the headings: dense registration started at
  // a sphere's centre does not reach a camera a metre or more away (another lane, a lower camera).
  // Default none.
  std::vector<Eigen::Vector3d> offsets;
  int offset_candidates = 2;
  // Before the refinement, the best candidate is registered again from the 26 neighbours of its
  // coarse position on a grid of this step (metres): the coarse level's minimum is a few tenths of
  // a metre wide, and the refinement from a position next to it can end in another one. Default 0
  // (off); the map relocaliser uses 0.3 m (24% -> 41% of the queries relocalised).
  double local_step = 0;
  // How many of the best-scoring candidates (coarse residual MAD) are refined (each with the
  // local step); the best is the converged refinement of lowest residual MAD, or the coarse best
  // when none converged. The coarse level's score alone picks a wrong place in a repetitive street
  // (another block's facades register about as well at 1/8 resolution). Default 1.
  int refine_candidates = 1;
  // Candidates registered at once (OpenMP threads; each registration single-threaded). The
  // result does not depend on it. Default 2.
  int threads = 2;
};

struct RelocaliseResult {
  int best = -1;                   // index into the candidates, -1 when none registered
  RegistrationResult registration;  // the full-resolution registration of the best candidate
  SE3d T_world_cur;
  std::vector<double> scores;      // per candidate: best coarse residual MAD (infinity: failed)
  // Per candidate: the residual MAD of its converged refinement (infinity: not refined, or it did
  // not converge).
  std::vector<double> refined_scores;
  bool ok() const { return best >= 0 && registration.converged(); }
};

RelocaliseResult Relocalise(const std::vector<RelocaliseCandidate>& candidates, const CurrentFrame& current,
                            const RelocaliseOptions& options = {});

// Options for references of `levels` pyramid levels: the coarse step on the two coarsest levels,
// the refinement on the others.
RelocaliseOptions RelocaliseOptionsForLevels(int levels);

}  // namespace spheremap::localizer
