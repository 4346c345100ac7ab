// Place recognition on real panoramas: ../shared/data/zind_sample_tour, 32 equirectangular photos
// of one house in 19 rooms (Zillow Indoor Dataset sample tour; academic use, see its README).
// Every room with several panoramas holds one out per fold (fold f: its f-th panorama; folds 0 and
// 1, which hold out 18 panoramas of 9 rooms); a network is trained on the rest (classes: the 19
// rooms) and each held-out panorama is classified from 12 views around it (mean of the class
// probabilities). Top-1 over the folds is the figure of issue 6.
#include <cstdio>
#include <map>
#include <regex>

#include "core/image_io.h"
#include "localizer/places/place_model.h"
#include "localizer/places/place_views.h"
#include "localizer/run_io.h"
#include "matchers.h"

namespace spheremap {
namespace {

namespace places = localizer::places;

TEST(ZindPlaces, HeldOutPanoramasAreRecognisedByRoom) {
  SKIP_WITHOUT_SHARED_DATA(dir, "zind_sample_tour");
  const std::regex name(R"(partial_room_(\d+)_pano_(\d+)\.jpg)");
  std::map<int, std::vector<std::pair<int, ImageU8>>> rooms;  // room -> (pano id, view source)
  for (const auto& e : std::filesystem::directory_iterator(dir / "000" / "panos")) {
    std::smatch m;
    const std::string f = e.path().filename().string();
    if (!std::regex_search(f, m, name)) continue;
    ASSERT_OK_AND_ASSIGN(ImageU8 pano, LoadRgb(e.path()));
    ASSERT_OK_AND_ASSIGN(ImageU8 src, places::ViewSource(pano, 512));
    rooms[std::stoi(m[1])].push_back({std::stoi(m[2]), std::move(src)});
  }
  ASSERT_EQ(rooms.size(), 19u);
  std::vector<int> room_ids;
  size_t max_panos = 0;
  for (auto& [r, p] : rooms) {
    std::sort(p.begin(), p.end(), [](const auto& a, const auto& b) { return a.first < b.first; });
    room_ids.push_back(r);
    max_panos = std::max(max_panos, p.size());
  }
  int queries = 0, top1 = 0, top3 = 0;
  for (size_t fold = 0; fold < std::min<size_t>(2, max_panos); ++fold) {
    // Training panoramas per class, and this fold's held-out ones.
    std::vector<std::vector<const ImageU8*>> train(room_ids.size());
    std::vector<std::pair<int, const ImageU8*>> held;
    for (size_t c = 0; c < room_ids.size(); ++c) {
      const auto& p = rooms[room_ids[c]];
      for (size_t i = 0; i < p.size(); ++i) {
        if (p.size() > 1 && i == fold % p.size() && fold < p.size()) {
          held.push_back({static_cast<int>(c), &p[i].second});
        } else {
          train[c].push_back(&p[i].second);
        }
      }
    }
    if (held.empty()) continue;
    places::PlaceTrainOptions o;
    o.epochs = 14;
    o.views_per_class = 40;
    o.seed = static_cast<uint32_t>(fold + 1);
    const places::ViewGenerator gen = [&](int label, std::mt19937* rng) {
      const auto& t = train[label];
      const ImageU8& src = *t[std::uniform_int_distribution<size_t>(0, t.size() - 1)(*rng)];
      ImageU8 v = places::RenderSphereView(src, places::SampleDirection(rng));
      places::Augment(&v, rng);
      return v;
    };
    places::PlaceTrainReport rep;
    ASSERT_OK_AND_ASSIGN(places::PlaceModel model, places::PlaceModel::Train(static_cast<int>(room_ids.size()), gen, o, &rep));
    for (const auto& [label, src] : held) {
      std::vector<double> p(room_ids.size(), 0.0);
      for (int k = 0; k < 12; ++k) {
        places::ViewDirection d;
        d.yaw = 2 * M_PI * k / 12;
        d.hfov_deg = 90;
        ASSERT_OK_AND_ASSIGN(std::vector<float> probs, model.Classify(places::RenderSphereView(*src, d)));
        for (size_t c = 0; c < p.size(); ++c) p[c] += probs[c];
      }
      std::vector<int> order(p.size());
      for (size_t c = 0; c < p.size(); ++c) order[c] = static_cast<int>(c);
      std::sort(order.begin(), order.end(), [&](int a, int b) { return p[a] > p[b]; });
      ++queries;
      top1 += order[0] == label;
      top3 += order[0] == label || order[1] == label || order[2] == label;
    }
    std::printf("zind fold %zu: %zu held out, training accuracy %.2f, %.1f s\n", fold, held.size(),
                rep.last_epoch_accuracy, rep.seconds);
  }
  std::printf("zind places: %d held-out panoramas of 9 rooms (19 classes), top-1 %d (%.0f%%), top-3 %d (%.0f%%)\n",
              queries, top1, 100.0 * top1 / queries, top3, 100.0 * top3 / queries);
  ASSERT_EQ(queries, 18);
  // Chance is 1 in 19. Measured (session 5): top-1 13 of 18 (72%), top-3 17 (94%); with all four
  // folds, 20 epochs of 48 views: 17 of 22 (77%), top-3 21 (95%). Bounds leave room for numerics.
  EXPECT_GE(top1, 9);
  EXPECT_GE(top3, 14);
}

}  // namespace
}  // namespace spheremap
