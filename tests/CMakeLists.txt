add_library(spheremap_shared_data STATIC testing/shared_data.cc)
add_library(spheremap::shared_data ALIAS spheremap_shared_data)
target_include_directories(spheremap_shared_data PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/testing)
add_library(spheremap_testing STATIC testing/testing.cc testing/gtest_main.cc testing/range_check.cc)
add_library(spheremap::testing ALIAS spheremap_testing)
target_include_directories(spheremap_testing PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/testing)
target_link_libraries(spheremap_testing PUBLIC GTest::gtest GTest::gmock spheremap::core spheremap::mapstore spheremap::shared_data)
# Map files of rendered spheres for the server's and the inspector's tests.
add_library(spheremap_synthetic_street STATIC testing/synthetic_street.cc)
add_library(spheremap::synthetic_street ALIAS spheremap_synthetic_street)
target_include_directories(spheremap_synthetic_street PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/testing)
target_link_libraries(spheremap_synthetic_street PUBLIC spheremap::core PRIVATE spheremap::localizer spheremap::mapstore)

spheremap_add_test(NAME tests/conventions_test SRCS conventions_test.cc LINK spheremap::localizer NEEDS_SHARED_DATA)
find_package(nlohmann_json REQUIRED)
spheremap_add_test(NAME tests/cli_test SRCS cli_test.cc LINK spheremap::localizer spheremap::pg_cluster nlohmann_json::nlohmann_json)

if(SPHEREMAP_BUILD_BENCHMARKS)
  add_executable(store_benchmark benchmarks/store_benchmark.cc)
  target_link_libraries(store_benchmark PRIVATE spheremap::localizer spheremap::mapstore spheremap::opencv spheremap::shared_data
                        benchmark::benchmark)
endif()
if(SPHEREMAP_BUILD_BENCHMARKS)
  add_executable(synth_benchmark benchmarks/synth_benchmark.cc)
  target_link_libraries(synth_benchmark PRIVATE spheremap::localizer benchmark::benchmark)
  add_executable(odometry_benchmark benchmarks/odometry_benchmark.cc)
  target_link_libraries(odometry_benchmark PRIVATE spheremap::localizer spheremap::shared_data spheremap::support benchmark::benchmark)
endif()
spheremap_add_test(NAME tests/courtyard_registration_test SRCS courtyard_registration_test.cc
                   LINK spheremap::localizer NEEDS_SHARED_DATA)
spheremap_add_test(NAME tests/rgbd_odometry_test SRCS rgbd_odometry_test.cc LINK spheremap::localizer NEEDS_SHARED_DATA)
spheremap_add_test(NAME tests/courtyard_mapping_test SRCS courtyard_mapping_test.cc LINK spheremap::localizer NEEDS_SHARED_DATA)

# Python tests (Debian's python3-grpcio and python3-protobuf): the wire API from another
# language, the deploy/ unit and config, and the end-to-end localisation against a served map.
# Debian's interpreter, where python3-grpcio is installed (not one earlier on PATH).
find_program(SPHEREMAP_PYTHON python3 PATHS /usr/bin NO_DEFAULT_PATH REQUIRED)
find_program(SPHEREMAP_GRPC_PYTHON_PLUGIN grpc_python_plugin REQUIRED)
foreach(py interop deploy kubernetes operations crash_ingest e2e_localize e2e_relocalise)
  add_test(NAME python/${py} COMMAND ${SPHEREMAP_PYTHON} -m unittest -v test_${py}
           WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/python)
  set_tests_properties(python/${py} PROPERTIES TIMEOUT 900
    ENVIRONMENT "SPHEREMAP_BIN_DIR=${CMAKE_BINARY_DIR};SPHEREMAP_SOURCE_DIR=${CMAKE_SOURCE_DIR};SPHEREMAP_PROTOC=${SPHEREMAP_PROTOC};SPHEREMAP_GRPC_PYTHON_PLUGIN=${SPHEREMAP_GRPC_PYTHON_PLUGIN};PYTHONDONTWRITEBYTECODE=1")
endforeach()

# Heavy tests take both cores, so that the timing-sensitive streaming tests (a sphere decoded in
# time or not) never run beside them: ctest -j2 runs a PROCESSORS 2 test alone.
set_tests_properties(tests/cli_test python/e2e_localize python/e2e_relocalise python/interop PROPERTIES PROCESSORS 2)
spheremap_add_test(NAME tests/zind_places_test SRCS zind_places_test.cc LINK spheremap::places spheremap::localizer NEEDS_SHARED_DATA)
set_tests_properties(tests/zind_places_test PROPERTIES PROCESSORS 2)
spheremap_add_test(NAME tests/kitti_stereo_test SRCS kitti_stereo_test.cc LINK spheremap::localizer NEEDS_SHARED_DATA)
