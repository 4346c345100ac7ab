// The channel target of an address: one server or a gRPC target as it is, a list of replicas
// resolved into one ipv4:/ipv6: target, malformed lists refused with what is wrong.

#include "client/channel.h"

#include "matchers.h"

namespace spheremap::client {
namespace {

using ::spheremap::testing::StatusIs;

TEST(ChannelTarget, OneServerOrAGrpcTargetIsTakenAsItIs) {
  EXPECT_EQ(*ChannelTarget("127.0.0.1:50051"), "127.0.0.1:50051");
  EXPECT_EQ(*ChannelTarget("maps.example.org:443"), "maps.example.org:443");
  EXPECT_EQ(*ChannelTarget("dns:///spheremapd.fleet:50051"), "dns:///spheremapd.fleet:50051");
}

TEST(ChannelTarget, AListOfReplicasIsOneTargetOfEveryAddress) {
  EXPECT_EQ(*ChannelTarget("127.0.0.1:5001,127.0.0.2:5002"), "ipv4:127.0.0.1:5001,127.0.0.2:5002");
  EXPECT_EQ(*ChannelTarget("[::1]:5001,[::1]:5002"), "ipv6:[::1]:5001,[::1]:5002");
  // A name is resolved (each of its addresses once); a repeated replica is one address.
  ASSERT_OK_AND_ASSIGN(std::string t, ChannelTarget("127.0.0.1:7000,127.0.0.1:7000,127.0.0.1:7001"));
  EXPECT_EQ(t, "ipv4:127.0.0.1:7000,127.0.0.1:7001");
  EXPECT_THAT(ChannelTarget("127.0.0.1:5001,nohost"), StatusIs(absl::StatusCode::kInvalidArgument, "'nohost' is not HOST:PORT"));
  EXPECT_THAT(ChannelTarget("127.0.0.1:5001,"), StatusIs(absl::StatusCode::kInvalidArgument, "is not HOST:PORT"));
  EXPECT_THAT(ChannelTarget("127.0.0.1:5001,no-such-host.invalid:5002"),
              StatusIs(absl::StatusCode::kInvalidArgument, "cannot resolve 'no-such-host.invalid'"));
  EXPECT_THAT(ChannelTarget("127.0.0.1:5001,[::1]:5002"), StatusIs(absl::StatusCode::kUnavailable, "mixes IPv4 and IPv6"));
}

TEST(ChannelTarget, TheServiceConfigBalancesChecksHealthAndRetriesReadsOnly) {
  const std::string config = kServiceConfig;
  EXPECT_NE(config.find("\"round_robin\""), std::string::npos);
  EXPECT_NE(config.find("\"serviceName\": \"spheremap.v1.MapService\""), std::string::npos);
  EXPECT_NE(config.find("\"GetSphere\""), std::string::npos);
  EXPECT_EQ(config.find("IngestSpheres"), std::string::npos);  // writes are never retried by gRPC
  EXPECT_EQ(config.find("DeleteMap"), std::string::npos);
  EXPECT_EQ(config.find("StreamSpheres"), std::string::npos);  // the streamer resumes itself
  // (gRPC accepting it is what every call of map_server_test and replicas_test relies on: a
  // channel with a service config gRPC rejects fails its calls.)
}

}  // namespace
}  // namespace spheremap::client
