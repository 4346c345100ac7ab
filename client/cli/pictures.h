#pragma once
// Pictures a person reads of a localisation run against a map (`spheremap demo`, `localize
// --plot`): the map seen from above with the trajectories, and real frames beside the views
// synthesised at their estimated poses. PNG files; OpenCV draws them.

#include <filesystem>
#include <vector>

#include "core/status.h"
#include "localizer/run_io.h"
#include "mapstore/map_store.h"

namespace spheremap::cli {

// Top view of the map: a metre grid with labelled axes and a scale bar; graph edges (grey;
// loop-closure edges, as the map stores them, orange); spheres; the ground truth `gt` (thin,
// black; may be empty) under the estimate `est`, coloured by its position error against `gt`
// (colour bar). Unavailable when the file cannot be written.
Status DrawMapPicture(mapstore::MapStore& store, const std::vector<localizer::TimedPose>& gt,
                      const std::vector<localizer::TimedPose>& est, const std::filesystem::path& out);

// Three real frames of `query` (at 15%, 50% and 85% of `est`, matched by stamp; top, labelled
// with their frame) over the views synthesised from the two nearest map spheres at their
// estimated poses (bottom, labelled with their mean difference); `mean_error` gets the mean
// absolute difference over the three. FailedPrecondition for an empty `est`.
Status DrawViews(mapstore::MapStore& store, const localizer::Run& query, const std::vector<localizer::TimedPose>& est,
                 const std::filesystem::path& out, double* mean_error);

}  // namespace spheremap::cli
