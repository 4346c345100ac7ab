#include "mapstore/types.h"

#include <cmath>

namespace spheremap {

const char* ChannelName(Channel c) {
  switch (c) {
    case Channel::kIntensity: return "intensity";
    case Channel::kRgb: return "rgb";
    case Channel::kDepth: return "depth";
    case Channel::kSaliency: return "saliency";
    case Channel::kSalientPoints: return "salient_points";
  }
  return "unknown";
}

const char* EdgeKindName(EdgeKind k) {
  switch (k) {
    case EdgeKind::kOdometry: return "odometry";
    case EdgeKind::kLoopClosure: return "loop_closure";
    case EdgeKind::kExternal: return "external";
  }
  return "unknown";
}

}  // namespace spheremap
