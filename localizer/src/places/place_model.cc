#include "localizer/places/place_model.h"

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <numeric>
#include <sstream>

#include <torch/torch.h>

namespace spheremap::localizer::places {
namespace {

constexpr char kMagic[4] = {'S', 'M', 'P', 'N'};
// 1: mean-pool head only; 2: the head is in the header.
constexpr uint32_t kFormatVersion = 2;

struct NetImpl : torch::nn::Module {
  NetImpl(const PlaceNetOptions& o, int classes) : options(o), num_classes(classes) {
    int in = o.grey ? 1 : 3;
    int c = o.base_channels;
    for (int b = 0; b < 4; ++b) {
      features->push_back(torch::nn::Conv2d(torch::nn::Conv2dOptions(in, c, 3).padding(1).bias(false)));
      features->push_back(torch::nn::BatchNorm2d(c));
      features->push_back(torch::nn::ReLU());
      features->push_back(torch::nn::MaxPool2d(2));
      in = c;
      c *= 2;
    }
    features->push_back(torch::nn::Conv2d(torch::nn::Conv2dOptions(in, in, 3).padding(1).bias(false)));
    features->push_back(torch::nn::BatchNorm2d(in));
    features->push_back(torch::nn::ReLU());
    register_module("features", features);
    // 64x48 halved four times: 4 x 3 cells.
    const int cells = (kViewWidth >> 4) * (kViewHeight >> 4);
    embed = register_module("embed", torch::nn::Linear(o.head == PlaceHead::kSpatial ? in * cells : in, o.embedding));
    class_weights = register_parameter("class_weights", torch::randn({classes, o.embedding}) * 0.05);
  }

  // x: B x C x H x W in [0, 1]. Each view is standardised first (over all its pixels and
  // channels together, so that hue survives: a yellow facade is not a red one), so that global
  // gain and bias (lighting) do not reach the network.
  torch::Tensor forward(torch::Tensor x) {
    const auto mean = x.mean({1, 2, 3}, true);
    const auto std = x.std({1, 2, 3}, true, true) + 0.02;
    x = (x - mean) / std;
    x = features->forward(x);
    x = options.head == PlaceHead::kSpatial ? x.flatten(1) : x.mean({2, 3});
    return torch::nn::functional::normalize(embed->forward(x), torch::nn::functional::NormalizeFuncOptions().dim(1));
  }
  torch::Tensor Logits(const torch::Tensor& e, double scale) {
    const auto w = torch::nn::functional::normalize(class_weights, torch::nn::functional::NormalizeFuncOptions().dim(1));
    return scale * e.mm(w.t());
  }

  PlaceNetOptions options;
  int num_classes;
  torch::nn::Sequential features;
  torch::nn::Linear embed{nullptr};
  torch::Tensor class_weights;
};
TORCH_MODULE(Net);

// Views (H x W x C uint8) to a B x C x H x W float tensor in [0, 1]; grey views replicate or RGB
// views are reduced to what the network takes.
Result<torch::Tensor> ToTensor(const std::vector<const ImageU8*>& views, bool grey) {
  const int C = grey ? 1 : 3;
  auto t = torch::empty({static_cast<int64_t>(views.size()), kViewHeight, kViewWidth, C}, torch::kUInt8);
  uint8_t* dst = t.data_ptr<uint8_t>();
  const size_t n = size_t(kViewWidth) * kViewHeight;
  for (size_t b = 0; b < views.size(); ++b) {
    const ImageU8& v = *views[b];
    if (v.width != kViewWidth || v.height != kViewHeight || (v.channels != 1 && v.channels != 3)) {
      return absl::InvalidArgumentError("place view must be 64x48 with 1 or 3 channels");
    }
    uint8_t* d = dst + b * n * C;
    const uint8_t* s = v.data.data();
    if (v.channels == C) {
      std::memcpy(d, s, n * C);
    } else if (C == 1) {  // RGB -> grey (BT.601, as ToGrey)
      for (size_t i = 0; i < n; ++i) d[i] = static_cast<uint8_t>((77 * s[3 * i] + 150 * s[3 * i + 1] + 29 * s[3 * i + 2] + 128) >> 8);
    } else {  // grey -> RGB
      for (size_t i = 0; i < n; ++i) d[3 * i] = d[3 * i + 1] = d[3 * i + 2] = s[i];
    }
  }
  return t.permute({0, 3, 1, 2}).to(torch::kFloat32).div_(255.0f).contiguous();
}

class ThreadsScope {
 public:
  explicit ThreadsScope(int n) : saved_(torch::get_num_threads()) {
    if (n > 0) torch::set_num_threads(n);
  }
  ~ThreadsScope() { torch::set_num_threads(saved_); }

 private:
  int saved_;
};

}  // namespace

struct PlaceModel::Impl {
  explicit Impl(Net n) : net(std::move(n)) {}
  Net net;
};

PlaceModel::PlaceModel() = default;
PlaceModel::~PlaceModel() = default;
PlaceModel::PlaceModel(PlaceModel&&) noexcept = default;
PlaceModel& PlaceModel::operator=(PlaceModel&&) noexcept = default;

int PlaceModel::dim() const { return impl_ ? impl_->net->options.embedding : 0; }
int PlaceModel::classes() const { return impl_ ? impl_->net->num_classes : 0; }
bool PlaceModel::grey() const { return impl_ && impl_->net->options.grey; }

Result<PlaceModel> PlaceModel::Train(int classes, const ViewGenerator& views, const PlaceTrainOptions& o,
                                     PlaceTrainReport* report, const Progress& progress) {
  if (classes < 2) return absl::InvalidArgumentError("place training needs at least 2 classes");
  if (o.epochs < 1 || o.views_per_class < 1 || o.batch < 2 || !(o.learning_rate > 0) || o.net.embedding < 8 ||
      o.net.base_channels < 4 || !(o.logit_scale > 0)) {
    return absl::InvalidArgumentError("place training: invalid options");
  }
  if (!views) return absl::InvalidArgumentError("place training: no view generator");
  try {
    ThreadsScope threads(o.threads);
    torch::manual_seed(o.seed);
    Net net(o.net, classes);
    net->train();
    torch::optim::Adam adam(net->parameters(), torch::optim::AdamOptions(o.learning_rate).weight_decay(o.weight_decay));
    std::mt19937 rng(o.seed);
    const auto t0 = std::chrono::steady_clock::now();
    const int64_t per_epoch = int64_t(classes) * o.views_per_class;
    const int64_t steps_per_epoch = (per_epoch + o.batch - 1) / o.batch;
    const int64_t total_steps = steps_per_epoch * o.epochs;
    int64_t step = 0;
    PlaceTrainReport rep;
    std::vector<int> labels(per_epoch);
    std::vector<ImageU8> batch_views(o.batch);
    std::vector<const ImageU8*> batch_ptrs(o.batch);
    for (int epoch = 0; epoch < o.epochs; ++epoch) {
      for (int64_t i = 0; i < per_epoch; ++i) labels[i] = static_cast<int>(i % classes);
      std::shuffle(labels.begin(), labels.end(), rng);
      double loss_sum = 0;
      int64_t correct = 0, seen = 0;
      for (int64_t first = 0; first < per_epoch; first += o.batch) {
        const int64_t n = std::min<int64_t>(o.batch, per_epoch - first);
        if (n < 2) break;  // batch-norm needs two views
        // Views are drawn in parallel, each with its own generator seeded from the run's.
        const uint32_t batch_seed = rng();
        const auto t_views = std::chrono::steady_clock::now();
#pragma omp parallel for schedule(dynamic, 4) num_threads(std::max(1, o.threads))
        for (int64_t b = 0; b < n; ++b) {
          std::mt19937 view_rng(batch_seed + static_cast<uint32_t>(b) * 2654435761u);
          batch_views[b] = views(labels[first + b], &view_rng);
          batch_ptrs[b] = &batch_views[b];
        }
        rep.view_seconds += std::chrono::duration<double>(std::chrono::steady_clock::now() - t_views).count();
        SM_ASSIGN_OR_RETURN(torch::Tensor x,
                            ToTensor(std::vector<const ImageU8*>(batch_ptrs.begin(), batch_ptrs.begin() + n), o.net.grey));
        auto y = torch::from_blob(labels.data() + first, {n}, torch::kInt32).to(torch::kLong);
        // Cosine annealing from the learning rate to 1/20 of it.
        const double lr = o.learning_rate * (0.05 + 0.95 * 0.5 * (1 + std::cos(M_PI * double(step) / total_steps)));
        for (auto& g : adam.param_groups()) static_cast<torch::optim::AdamOptions&>(g.options()).lr(lr);
        adam.zero_grad();
        const auto logits = net->Logits(net->forward(x), o.logit_scale);
        const auto loss = torch::nn::functional::cross_entropy(logits, y);
        loss.backward();
        adam.step();
        ++step;
        loss_sum += loss.item<double>() * n;
        correct += logits.argmax(1).eq(y).sum().item<int64_t>();
        seen += n;
      }
      rep.epochs = epoch + 1;
      rep.images += seen;
      rep.last_epoch_loss = seen ? loss_sum / seen : 0;
      rep.last_epoch_accuracy = seen ? double(correct) / seen : 0;
      rep.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
      if (progress) progress("train places", epoch + 1, o.epochs);
      if (o.max_seconds > 0 && rep.seconds > o.max_seconds && epoch + 1 < o.epochs) {
        rep.stopped_by_time = true;
        break;
      }
    }
    net->eval();
    if (report) *report = rep;
    PlaceModel m;
    m.impl_ = std::make_unique<Impl>(net);
    return m;
  } catch (const c10::Error& e) {
    return absl::InternalError(std::string("place training failed in libtorch: ") + e.what_without_backtrace());
  }
}

Result<std::vector<float>> PlaceModel::Embed(const std::vector<const ImageU8*>& views) const {
  if (!impl_) return absl::FailedPreconditionError("place model not loaded");
  if (views.empty()) return std::vector<float>();
  try {
    torch::NoGradGuard no_grad;
    SM_ASSIGN_OR_RETURN(torch::Tensor x, ToTensor(views, impl_->net->options.grey));
    const auto e = impl_->net->forward(x).contiguous();
    const float* p = e.data_ptr<float>();
    return std::vector<float>(p, p + e.numel());
  } catch (const c10::Error& e) {
    return absl::InternalError(std::string("place embedding failed in libtorch: ") + e.what_without_backtrace());
  }
}

Result<std::vector<float>> PlaceModel::Classify(const ImageU8& view) const {
  if (!impl_) return absl::FailedPreconditionError("place model not loaded");
  try {
    torch::NoGradGuard no_grad;
    SM_ASSIGN_OR_RETURN(torch::Tensor x, ToTensor({&view}, impl_->net->options.grey));
    // The scale does not change the ranking; 16 gives readable probabilities.
    const auto p = torch::softmax(impl_->net->Logits(impl_->net->forward(x), 16.0), 1).contiguous();
    const float* d = p.data_ptr<float>();
    return std::vector<float>(d, d + p.numel());
  } catch (const c10::Error& e) {
    return absl::InternalError(std::string("place classification failed in libtorch: ") + e.what_without_backtrace());
  }
}

namespace {
void PutU32(std::string* s, uint32_t v) {
  for (int i = 0; i < 4; ++i) s->push_back(static_cast<char>(v >> (8 * i)));
}
uint32_t GetU32(std::string_view s, size_t at) {
  uint32_t v = 0;
  for (int i = 0; i < 4; ++i) v |= uint32_t(static_cast<uint8_t>(s[at + i])) << (8 * i);
  return v;
}
constexpr size_t kHeaderSizeV1 = 4 + 4 * 6;
constexpr size_t kHeaderSize = 4 + 4 * 7;
}  // namespace

Result<std::string> PlaceModel::Serialize() const {
  if (!impl_) return absl::FailedPreconditionError("place model not loaded");
  try {
    torch::serialize::OutputArchive archive;
    impl_->net->save(archive);
    std::ostringstream os;
    archive.save_to(os);
    const std::string body = os.str();
    std::string out(kMagic, 4);
    const auto& o = impl_->net->options;
    PutU32(&out, kFormatVersion);
    PutU32(&out, static_cast<uint32_t>(o.base_channels));
    PutU32(&out, static_cast<uint32_t>(o.embedding));
    PutU32(&out, o.grey ? 1 : 0);
    PutU32(&out, static_cast<uint32_t>(impl_->net->num_classes));
    PutU32(&out, static_cast<uint32_t>(o.head));
    PutU32(&out, static_cast<uint32_t>(body.size()));
    out += body;
    return out;
  } catch (const c10::Error& e) {
    return absl::InternalError(std::string("place model serialisation failed: ") + e.what_without_backtrace());
  }
}

Result<PlaceModel> PlaceModel::Deserialize(std::string_view bytes) {
  if (bytes.size() < kHeaderSizeV1 || std::memcmp(bytes.data(), kMagic, 4) != 0) {
    return absl::DataLossError("not a spheremap place model");
  }
  const uint32_t version = GetU32(bytes, 4);
  if (version != 1 && version != kFormatVersion) {
    return absl::UnimplementedError("place model format " + std::to_string(version) + " is not supported");
  }
  const size_t header = version == 1 ? kHeaderSizeV1 : kHeaderSize;
  if (bytes.size() < header) return absl::DataLossError("place model header is truncated");
  PlaceNetOptions o;
  o.base_channels = static_cast<int>(GetU32(bytes, 8));
  o.embedding = static_cast<int>(GetU32(bytes, 12));
  o.grey = GetU32(bytes, 16) != 0;
  const int classes = static_cast<int>(GetU32(bytes, 20));
  const uint32_t head = version == 1 ? 0u : GetU32(bytes, 24);
  o.head = static_cast<PlaceHead>(head);
  const size_t body = GetU32(bytes, header - 4);
  if (o.base_channels < 4 || o.base_channels > 256 || o.embedding < 8 || o.embedding > 4096 || classes < 2 ||
      classes > 1000000 || head > 1 || body != bytes.size() - header) {
    return absl::DataLossError("place model header is damaged");
  }
  try {
    Net net(o, classes);
    torch::serialize::InputArchive archive;
    std::istringstream is(std::string(bytes.substr(header)));
    archive.load_from(is);
    // The archive replaces the tensors, shapes and all: they must be the header's network.
    std::vector<std::vector<int64_t>> shapes;
    for (const auto& t : net->parameters()) shapes.push_back(t.sizes().vec());
    for (const auto& t : net->buffers()) shapes.push_back(t.sizes().vec());
    net->load(archive);
    size_t i = 0;
    for (const auto& t : net->parameters()) {
      if (t.sizes().vec() != shapes[i++]) return absl::DataLossError("place model does not load: its tensors are not the header's network");
    }
    for (const auto& t : net->buffers()) {
      if (t.sizes().vec() != shapes[i++]) return absl::DataLossError("place model does not load: its tensors are not the header's network");
    }
    net->eval();
    PlaceModel m;
    m.impl_ = std::make_unique<Impl>(net);
    return m;
  } catch (const c10::Error& e) {
    return absl::DataLossError(std::string("place model does not load: ") + e.what_without_backtrace());
  } catch (const std::exception& e) {
    return absl::DataLossError(std::string("place model does not load: ") + e.what());
  }
}

}  // namespace spheremap::localizer::places
