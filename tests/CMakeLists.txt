add_library(spheremap_testing STATIC testing/testing.cc testing/gtest_main.cc)
add_library(spheremap::testing ALIAS spheremap_testing)
target_include_directories(spheremap_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/testing)
target_link_libraries(spheremap_testing PUBLIC GTest::gtest GTest::gmock spheremap::mapstore)

spheremap_add_test(NAME tests/conventions_test SRCS conventions_test.cc LINK spheremap::localizer NEEDS_SHARED_DATA)
find_package(nlohmann_json REQUIRED)
spheremap_add_test(NAME tests/cli_test SRCS cli_test.cc LINK spheremap::localizer nlohmann_json::nlohmann_json)

if(SPHEREMAP_BUILD_BENCHMARKS)
  add_executable(store_benchmark benchmarks/store_benchmark.cc)
  target_link_libraries(store_benchmark PRIVATE spheremap::localizer spheremap::mapstore spheremap::opencv benchmark::benchmark)
endif()
if(SPHEREMAP_BUILD_BENCHMARKS)
  add_executable(synth_benchmark benchmarks/synth_benchmark.cc)
  target_link_libraries(synth_benchmark PRIVATE spheremap::localizer benchmark::benchmark)
endif()
spheremap_add_test(NAME tests/courtyard_registration_test SRCS courtyard_registration_test.cc
                   LINK spheremap::localizer NEEDS_SHARED_DATA)
