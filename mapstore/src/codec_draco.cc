// Draco point clouds; the only file that includes Draco headers.

#include <draco/compression/decode.h>
#include <draco/compression/encode.h>
#include <draco/point_cloud/point_cloud_builder.h>

#include "mapstore/cloud.h"

namespace spheremap::mapstore {

Result<DracoResult> EncodeDraco(const PointCloud& c, const DracoOptions& o) {
  if (c.points.empty()) return absl::InvalidArgumentError("draco: empty point cloud");
  if (c.colours.size() != c.points.size()) return absl::InvalidArgumentError("draco: one colour per point required");
  if (o.position_bits < 1 || o.position_bits > 30) return absl::InvalidArgumentError("draco: position_bits in 1..30");
  draco::PointCloudBuilder builder;
  builder.Start(static_cast<draco::PointIndex::ValueType>(c.size()));
  const int pos = builder.AddAttribute(draco::GeometryAttribute::POSITION, 3, draco::DT_FLOAT32);
  const int col = builder.AddAttribute(draco::GeometryAttribute::COLOR, 3, draco::DT_UINT8);
  Eigen::Vector3f lo = c.points[0], hi = c.points[0];
  for (draco::PointIndex i(0); i < static_cast<uint32_t>(c.size()); ++i) {
    builder.SetAttributeValueForPoint(pos, i, c.points[i.value()].data());
    builder.SetAttributeValueForPoint(col, i, c.colours[i.value()].data());
    lo = lo.cwiseMin(c.points[i.value()]);
    hi = hi.cwiseMax(c.points[i.value()]);
  }
  std::unique_ptr<draco::PointCloud> pc = builder.Finalize(false);
  if (!pc) return absl::InternalError("draco: could not build the point cloud");
  draco::Encoder encoder;
  encoder.SetAttributeQuantization(draco::GeometryAttribute::POSITION, o.position_bits);
  encoder.SetSpeedOptions(o.speed, o.speed);
  draco::EncoderBuffer buffer;
  const draco::Status st = encoder.EncodePointCloudToBuffer(*pc, &buffer);
  if (!st.ok()) return absl::InternalError(std::string("draco encode: ") + st.error_msg());
  DracoResult r;
  r.bytes.assign(buffer.data(), buffer.size());
  const double extent = (hi - lo).maxCoeff();
  r.max_position_error = extent / ((1 << o.position_bits) - 1) / 2.0;
  return r;
}

namespace {

// The Draco bitstream header (draco/compression/point_cloud/point_cloud_decoder.cc, version 2.x):
// "DRACO", major, minor, encoder type (0 = point cloud), method, flags (uint16 LE); a point cloud
// without metadata then starts its geometry with the point count (int32 LE).
constexpr size_t kHeaderBytes = 11;
constexpr uint16_t kMetadataFlag = 0x8000;

Status CheckDracoHeader(std::string_view b, int64_t max_points) {
  if (b.size() < kHeaderBytes + 4 || b.substr(0, 5) != "DRACO") return absl::DataLossError("draco: not a Draco stream");
  const auto u8 = [&](size_t i) { return static_cast<uint8_t>(b[i]); };
  if (u8(5) != 2) return absl::DataLossError("draco: bitstream version " + std::to_string(u8(5)) + " (2.x expected)");
  if (u8(7) != 0) return absl::DataLossError("draco: a mesh, not a point cloud");
  const uint16_t flags = static_cast<uint16_t>(u8(9) | (u8(10) << 8));
  if (flags & kMetadataFlag) return absl::DataLossError("draco: metadata is not accepted");
  const int32_t n = static_cast<int32_t>(uint32_t(u8(11)) | (uint32_t(u8(12)) << 8) | (uint32_t(u8(13)) << 16) |
                                         (uint32_t(u8(14)) << 24));
  if (n <= 0) return absl::DataLossError("draco: point count " + std::to_string(n));
  if (n > max_points) {
    return absl::ResourceExhaustedError("draco: " + std::to_string(n) + " points, over the cap of " +
                                        std::to_string(max_points));
  }
  return absl::OkStatus();
}

}  // namespace

Result<PointCloud> DecodeDraco(std::string_view bytes, int64_t max_points) {
  SM_RETURN_IF_ERROR(CheckDracoHeader(bytes, max_points));
  draco::DecoderBuffer buffer;
  buffer.Init(bytes.data(), bytes.size());
  draco::Decoder decoder;
  auto decoded = decoder.DecodePointCloudFromBuffer(&buffer);
  if (!decoded.ok()) return absl::DataLossError(std::string("draco decode: ") + decoded.status().error_msg());
  const std::unique_ptr<draco::PointCloud> pc = std::move(decoded).value();
  const draco::PointAttribute* pos = pc->GetNamedAttribute(draco::GeometryAttribute::POSITION);
  const draco::PointAttribute* col = pc->GetNamedAttribute(draco::GeometryAttribute::COLOR);
  if (!pos) return absl::DataLossError("draco: no position attribute");
  PointCloud out;
  out.points.resize(pc->num_points());
  out.colours.resize(pc->num_points(), {0, 0, 0});
  for (draco::PointIndex i(0); i < pc->num_points(); ++i) {
    pos->GetMappedValue(i, out.points[i.value()].data());
    if (col) col->GetMappedValue(i, out.colours[i.value()].data());
  }
  return out;
}

}  // namespace spheremap::mapstore
