// Any bytes as each request the server validates (server/src/request_checks.h), through its check;
// a request the check accepts must hold what the handler relies on (asserted: a violation aborts
// and libFuzzer keeps the input). A stream update that passes is also planned
// (server/stream_planner.h) against a fixed strip of candidate spheres.
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "request_checks.h"

namespace {

namespace v1 = ::spheremap::v1;
using namespace spheremap;
using namespace spheremap::server;

void Require(bool ok) {
  if (!ok) std::abort();
}

const std::vector<StreamCandidate>& Candidates() {
  static const std::vector<StreamCandidate> c = [] {
    std::vector<StreamCandidate> out;
    for (int i = 0; i < 64; ++i) {
      StreamCandidate s;
      s.header.id = i + 1;
      s.header.revision = i % 3;
      s.header.pose.translation = Eigen::Vector3d(4.0 * i - 100, (i % 5) - 2.0, 1.5);
      s.salient_bytes = i % 4 == 0 ? 0 : 20000 + i;
      s.full_bytes = 300000 + 1000 * i;
      s.wanted_sectors = i % 3 == 1 ? 0b00011000u : i % 3 == 2 ? 0b11000001u : 0u;  // some seen in part
      out.push_back(s);
    }
    return out;
  }();
  return c;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const int n = static_cast<int>(size);
  const ServiceLimits limits;
  {
    v1::QueryNearestRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto q = CheckQueryNearest(r, limits); q.ok()) {
        Require(q->k >= 1 && q->k <= limits.max_k && q->fetch >= q->k && q->fetch <= 8 * limits.max_k);
        Require(q->position.allFinite() && q->radius > 0 && q->max_heading_difference > 0);
        Require(!q->heading || std::isfinite(*q->heading));
      }
    }
  }
  {
    v1::GetSphereRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto s = CheckSelection(r.channels(), r.level(), r.saliency_budget()); s.ok()) {
        Require(s->level >= -1 && s->level <= 15 && s->channels.size() <= 64);
      }
    }
  }
  {
    v1::ListTilesRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto b = CheckListTiles(r); b.ok()) Require(b->IsValid());
    }
  }
  {
    v1::GetGraphRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto b = CheckGetGraph(r, limits); b.ok()) {
        Require(b->IsValid() && (b->max.x() - b->min.x()) * (b->max.y() - b->min.y()) <= limits.max_box_area_m2);
      }
    }
  }
  {
    v1::GetTileCloudRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto q = CheckGetTileCloud(r); q.ok()) {
        Require(q->cloud.level >= 0 && q->cloud.level <= 15 && q->cloud.stride >= 1 && q->cloud.stride <= 64);
      }
    }
  }
  {
    v1::RenderViewRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto q = CheckRenderView(r); q.ok()) {
        Require(q->camera.IsValid() && q->camera.width <= 4096 && q->camera.height <= 4096);
        Require(q->spheres >= 1 && q->spheres <= 8 && q->max_distance > 0 && std::isfinite(q->max_distance));
        Require(q->pose.IsValid());
      }
    }
  }
  {
    v1::RankPlacesRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto q = CheckRankPlaces(r); q.ok()) {
        Require(q->k >= 1 && q->k <= 100 && q->prior_radius >= 0 && std::isfinite(q->prior_radius));
        Require(!q->prior || q->prior->allFinite());
        Require(!q->camera || q->camera->kind == CameraKind::kPinhole);
      }
    }
  }
  {
    v1::GetChangesRequest r;
    if (r.ParseFromArray(data, n)) {
      if (auto q = CheckGetChanges(r); q.ok()) Require(*q >= 0);
    }
  }
  {
    v1::StreamSpheresRequest r;
    if (r.ParseFromArray(data, n)) {
      (void)CheckStreamChannels(r);
      if (auto s = CheckStreamUpdate(r); s.ok()) {
        Require(s->position.allFinite() && s->velocity.norm() <= 200 && s->budget_bytes > 0);
        Require(s->horizon_s > 0 && s->horizon_s <= 60 && s->radius > 0 && s->radius <= 1000);
        Require(s->sphere_spacing >= 0 && s->sphere_spacing <= 1000);
        Require(s->nearest_spheres >= 0 && s->nearest_spheres <= 16);
        Require(s->salient_tiers >= 0 && s->salient_tiers <= 4);
        const StreamPlan plan = PlanStream(*s, Candidates());
        int64_t pushed = 0;
        for (const PlannedPush& p : plan.pushes) {
          Require(p.bytes > 0 && p.need_s >= 0 && std::isfinite(p.need_s));
          Require(!p.adds || (p.sectors != 0 && (p.sectors & ~p.held_after) == 0));
          pushed += p.bytes;
        }
        (void)pushed;
        Require(plan.drops.size() <= s->held.size());
        (void)PredictionBox(*s);
      }
    }
  }
  return 0;
}
