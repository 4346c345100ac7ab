# client/: the `spheremap` command-line tool (the localiser client library joins it in its issue).
find_package(nlohmann_json REQUIRED)

add_executable(spheremap
  cli/main.cc cli/cli_util.cc cli/synth.cc cli/build_gt.cc cli/inspect.cc cli/export_cloud.cc cli/bench_store.cc
  cli/odometry.cc cli/eval.cc cli/bench_register.cc)
target_link_libraries(spheremap PRIVATE spheremap::localizer spheremap::mapstore spheremap::opencv CLI11::CLI11
                      spdlog::spdlog nlohmann_json::nlohmann_json)
spheremap_set_warnings(spheremap)
set_target_properties(spheremap PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)
