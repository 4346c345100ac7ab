# client/: the localiser client library (spheremap::client) and the `spheremap` command-line tool.
find_package(nlohmann_json REQUIRED)

spheremap_add_library(NAME client
  SRCS src/map_client.cc src/sphere_streamer.cc src/remote_relocaliser.cc
  PUBLIC_LINK spheremap::mapstore spheremap::localizer spheremap::places_core
  PRIVATE_LINK spheremap::proto spheremap::opencv Threads::Threads)

add_executable(spheremap
  cli/main.cc cli/cli_util.cc cli/synth.cc cli/build.cc cli/export_trajectory.cc cli/demo.cc cli/render.cc cli/map_diff.cc cli/bench_stereo.cc cli/build_gt.cc cli/inspect.cc cli/export_cloud.cc cli/bench_store.cc
  cli/odometry.cc cli/eval.cc cli/bench_register.cc cli/bench_peers.cc cli/register.cc
  cli/localize.cc cli/ingest.cc cli/bench_server.cc cli/bench_util.cc cli/train_places.cc cli/bench_places.cc cli/relocalise.cc)
target_link_libraries(spheremap PRIVATE spheremap::places spheremap::client spheremap::server spheremap::proto spheremap::bench_proto spheremap::localizer spheremap::mapstore spheremap::opencv
                      CLI11::CLI11 spdlog::spdlog nlohmann_json::nlohmann_json OpenMP::OpenMP_CXX)
spheremap_set_warnings(spheremap)
set_target_properties(spheremap PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# Optional peers of bench-peers (benchmark only): OpenCV's rgbd module (libopencv-contrib-dev, a
# dependency of libopencv-dev on Debian) and Open3D (libopen3d-dev, scripts/install-deps.sh --peers).
find_package(OpenCV QUIET COMPONENTS rgbd)
if(OpenCV_rgbd_FOUND OR EXISTS "/usr/include/opencv4/opencv2/rgbd.hpp")
  target_compile_definitions(spheremap PRIVATE SPHEREMAP_HAVE_OPENCV_RGBD=1)
  target_link_libraries(spheremap PRIVATE opencv_rgbd)
  message(STATUS "bench-peers: with OpenCV RgbdOdometry")
endif()
find_package(Open3D QUIET)
if(Open3D_FOUND)
  target_compile_definitions(spheremap PRIVATE SPHEREMAP_HAVE_OPEN3D=1)
  target_link_libraries(spheremap PRIVATE Open3D::Open3D)
  message(STATUS "bench-peers: with Open3D ${Open3D_VERSION}")
else()
  message(STATUS "bench-peers: Open3D not found, its comparison will be skipped")
endif()

spheremap_add_test(NAME client/streamed_tracking_test SRCS src/streamed_tracking_test.cc
                   LINK spheremap::client spheremap::server spheremap::localizer spheremap::mapstore)
set_tests_properties(client/streamed_tracking_test PROPERTIES PROCESSORS 2)
