#pragma once
// The place-recognition network (Bag et al.: a modified AlexNet trained per map section, sized
// here for a CPU): blocks of convolution, batch-norm, ReLU and max-pool on a 64x48 view, then a
// linear layer from the last feature map's cells (or their global average, PlaceHead) to a
// unit-length embedding. Trained as a classifier of places
// (cosine softmax over the classes' weight vectors), so that the embedding itself is a global
// descriptor: a query is ranked against any sphere by the cosine of their embeddings, and a sphere
// added after training joins by being described, not by retraining.
// Built on libtorch; no torch type appears in this header.
// Thread-safety: Embed may be called from several threads at once; Train is a free function.

#include <functional>
#include <memory>
#include <random>
#include <string>
#include <string_view>
#include <vector>

#include "localizer/places/place_views.h"
#include "localizer/progress.h"
#include "core/status.h"

namespace spheremap::localizer::places {

// How the last feature map (128 channels x 4 x 3 cells for 64x48 views) becomes the embedding.
enum class PlaceHead : uint32_t {
  kMeanPool = 0,  // global average pooling: where in the view a feature is, is lost
  kSpatial = 1,   // every cell's features (flattened, as AlexNet's fully connected layers): the
                  // layout of a place (a tall building left, sky right) is part of its descriptor
};

struct PlaceNetOptions {
  int base_channels = 16;  // channels of the first block; doubled per block (16, 32, 64, 128)
  int embedding = 128;     // descriptor length
  bool grey = false;       // train and infer on grey views (maps without RGB)
  PlaceHead head = PlaceHead::kMeanPool;  // kSpatial: +3 points top-1 on the synthetic city, -16 on ZInD (session 13)
};

struct PlaceTrainOptions {
  PlaceNetOptions net;
  // 24 measured no better on the 1,022-sphere map (top-1 15% vs 19%) and took 13.5 min; 18 -> 16 in
  // session 13 to make room for the appearance signatures within 10 minutes.
  int epochs = 16;
  int views_per_class = 24;  // augmented views per class and epoch
  int batch = 64;
  double learning_rate = 3e-3;  // Adam, cosine-annealed to 1/20 over the run
  double weight_decay = 1e-4;
  double logit_scale = 16;      // cosine softmax temperature
  int threads = 2;              // torch's intra-op threads
  uint32_t seed = 1;
  double max_seconds = 0;       // stop after this long (0: no limit); the report says so
  AugmentOptions augment;
};

// One training view of class `label`, drawn with `rng` (the caller renders and augments). Called
// from several threads at once (one generator each).
using ViewGenerator = std::function<ImageU8(int label, std::mt19937* rng)>;

struct PlaceTrainReport {
  int epochs = 0;
  int64_t images = 0;
  double seconds = 0;
  double view_seconds = 0;  // of `seconds`: rendering and augmenting the views (the rest: the network)
  double last_epoch_loss = 0;
  double last_epoch_accuracy = 0;  // on the augmented training views of the last epoch
  bool stopped_by_time = false;
};

class PlaceModel {
 public:
  PlaceModel();
  ~PlaceModel();
  PlaceModel(PlaceModel&&) noexcept;
  PlaceModel& operator=(PlaceModel&&) noexcept;

  // Trains a network for `classes` places. InvalidArgument for fewer than 2 classes or bad
  // options; Internal when the framework fails.
  static Result<PlaceModel> Train(int classes, const ViewGenerator& views, const PlaceTrainOptions& options,
                                  PlaceTrainReport* report = nullptr, const Progress& progress = nullptr);

  // Unit-length embeddings of views in the network's format (QueryView / RenderSphereView):
  // dim() floats per view, in order. InvalidArgument for a view of another size.
  Result<std::vector<float>> Embed(const std::vector<const ImageU8*>& views) const;

  // The trained classifier's class scores (softmax) for one view; used by tests and bench-places.
  Result<std::vector<float>> Classify(const ImageU8& view) const;

  // A self-describing byte string (header + framework archive); Deserialize verifies it
  // (DataLoss for damaged or foreign bytes).
  Result<std::string> Serialize() const;
  static Result<PlaceModel> Deserialize(std::string_view bytes);

  bool valid() const { return impl_ != nullptr; }
  int dim() const;
  int classes() const;
  bool grey() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

}  // namespace spheremap::localizer::places
