# client/: the localiser client library (spheremap::client) and the `spheremap` command-line tool.
find_package(nlohmann_json REQUIRED)  # also in cmake/SpheremapDependencies.cmake

spheremap_add_library(NAME client
  SRCS src/map_client.cc src/sphere_streamer.cc src/remote_relocaliser.cc src/disk_cache.cc
  PUBLIC_LINK spheremap::mapstore spheremap::localizer spheremap::places_core
  PRIVATE_LINK spheremap::proto spheremap::opencv SQLite::SQLite3 Threads::Threads)

# The command-line tools, thin Run<Command> functions over the libraries (client/cli/), in three
# binaries so that a command links and loads only what it uses: `spheremap` (user commands; it
# hands the others to its siblings, client/cli/tool.h), `spheremap-places` (learned place
# recognition on libtorch) and `spheremap-bench` (the demo and the benchmarks, their peers).
add_library(spheremap_cli_support STATIC cli/cli_util.cc cli/tool.cc cli/server_flags.cc cli/pictures.cc)
target_link_libraries(spheremap_cli_support PUBLIC spheremap::localizer spheremap::mapstore spheremap::support spheremap::client
                      CLI11::CLI11 spdlog::spdlog nlohmann_json::nlohmann_json PRIVATE spheremap::opencv)
spheremap_set_warnings(spheremap_cli_support)

add_executable(spheremap
  cli/main.cc cli/synth.cc cli/build.cc cli/export_trajectory.cc cli/export_geojson.cc cli/render.cc cli/map_diff.cc cli/build_gt.cc
  cli/inspect.cc cli/export_cloud.cc cli/odometry.cc cli/eval.cc cli/register.cc cli/ingest.cc cli/token.cc
  cli/check.cc cli/loadtest.cc cli/copy.cc)
target_link_libraries(spheremap PRIVATE spheremap_cli_support spheremap::client spheremap::proto spheremap::localizer
                      spheremap::server_core absl::strings
                      spheremap::mapstore spheremap::opencv OpenMP::OpenMP_CXX)

add_executable(spheremap-places cli/places_main.cc cli/train_places.cc cli/relocalise.cc cli/localize.cc)
target_link_libraries(spheremap-places PRIVATE spheremap_cli_support spheremap::places spheremap::client spheremap::proto
                      spheremap::localizer spheremap::mapstore OpenMP::OpenMP_CXX)

add_executable(spheremap-bench
  cli/bench_main.cc cli/demo.cc cli/demo_city.cc cli/bench_stream.cc cli/bench_store.cc cli/bench_register.cc cli/bench_peers.cc cli/bench_server.cc
  cli/bench_util.cc cli/bench_stereo.cc cli/bench_places.cc cli/bench_fleet.cc)
target_link_libraries(spheremap-bench PRIVATE spheremap_cli_support spheremap::places spheremap::client spheremap::server
                      spheremap::proto spheremap::bench_proto spheremap::localizer spheremap::mapstore spheremap::opencv
                      spheremap::link_proxy spheremap::pg_cluster OpenMP::OpenMP_CXX)

# The commands compile in batches of 6 files (CMake's unity build): they share CLI11, json, spdlog
# and the libraries' headers, whose templates each file instantiated again. 555 -> ~200 s of CPU
# for a clean build of the three tools (the whole build was ~1,420 s); CI stays under 30 minutes.
# A command's file-local helpers live in anonymous namespaces under distinct names.
foreach(tool spheremap spheremap-places spheremap-bench)
  set_target_properties(${tool} PROPERTIES UNITY_BUILD ON UNITY_BUILD_BATCH_SIZE 6)
  spheremap_set_warnings(${tool})
  set_target_properties(${tool} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
endforeach()

# Optional peers of bench-peers (benchmark only): OpenCV's rgbd module (libopencv-contrib-dev, a
# dependency of libopencv-dev on Debian) and Open3D (libopen3d-dev, scripts/install-deps.sh --peers).
find_package(OpenCV QUIET COMPONENTS rgbd)
if(OpenCV_rgbd_FOUND OR EXISTS "/usr/include/opencv4/opencv2/rgbd.hpp")
  target_compile_definitions(spheremap-bench PRIVATE SPHEREMAP_HAVE_OPENCV_RGBD=1)
  target_link_libraries(spheremap-bench PRIVATE opencv_rgbd)
  message(STATUS "bench-peers: with OpenCV RgbdOdometry")
endif()
find_package(Open3D QUIET)
if(Open3D_FOUND)
  target_compile_definitions(spheremap-bench PRIVATE SPHEREMAP_HAVE_OPEN3D=1)
  target_link_libraries(spheremap-bench PRIVATE Open3D::Open3D)
  message(STATUS "bench-peers: with Open3D ${Open3D_VERSION}")
else()
  message(STATUS "bench-peers: Open3D not found, its comparison will be skipped")
endif()

spheremap_add_test(NAME client/streamed_tracking_test SRCS src/streamed_tracking_test.cc
                   LINK spheremap::client spheremap::server spheremap::localizer spheremap::mapstore spheremap::link_proxy
                        SQLite::SQLite3)
set_tests_properties(client/streamed_tracking_test PROPERTIES PROCESSORS 2)
spheremap_add_test(NAME client/disk_cache_test SRCS src/disk_cache_test.cc
                   LINK spheremap::client spheremap::mapstore SQLite::SQLite3)
spheremap_add_test(NAME client/channel_test SRCS src/channel_test.cc LINK spheremap::client)
