# All third-party dependencies, found once, wrapped in spheremap::third_party_* targets
# so that component CMakeLists never name a vendor target directly.
find_package(Threads REQUIRED)
find_package(OpenMP REQUIRED)
find_package(PkgConfig REQUIRED)
find_package(absl REQUIRED)
find_package(Eigen3 3.3 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs calib3d features2d video)
find_package(SQLite3 REQUIRED)
find_package(zstd REQUIRED)
find_package(draco REQUIRED)
find_package(ZLIB REQUIRED)
find_package(Ceres 2 REQUIRED)
# OpenEXR through pkg-config: Debian 12's Imath CMake config names a missing PyImath library.
pkg_check_modules(OpenEXR REQUIRED IMPORTED_TARGET OpenEXR)
# libpng for writing runs with a chosen row filter (OpenCV picks them adaptively; see run_io.cc).
pkg_check_modules(PNG REQUIRED IMPORTED_TARGET libpng)
# libdeflate inflates the PNGs of runs ~4x faster than zlib (localizer/src/png_reader.h).
pkg_check_modules(deflate REQUIRED IMPORTED_TARGET libdeflate)
# libjpeg and libwebp read the size an encoded image claims before anything decodes it
# (core/image_header.h).
pkg_check_modules(jpeg REQUIRED IMPORTED_TARGET libjpeg)
pkg_check_modules(webp REQUIRED IMPORTED_TARGET libwebp)
# PostgreSQL's client library (issue 24: the fleet backend; the tests' throwaway cluster).
pkg_check_modules(libpq REQUIRED IMPORTED_TARGET libpq)
# PROJ (issue 24: WGS84 <-> the map's local east-north-up frame, mapstore/geodesy.h).
pkg_check_modules(proj REQUIRED IMPORTED_TARGET proj)
# OpenSSL: token hashing and random tokens (server/auth.h); gRPC's TLS is its own.
find_package(OpenSSL REQUIRED)
find_package(nlohmann_json REQUIRED)
find_package(CLI11 REQUIRED)
find_package(spdlog REQUIRED)
if(SPHEREMAP_BUILD_TESTS)
  find_package(GTest REQUIRED)
endif()
if(SPHEREMAP_BUILD_BENCHMARKS)
  find_package(benchmark REQUIRED)
endif()

add_library(spheremap_third_party_opencv INTERFACE)
target_include_directories(spheremap_third_party_opencv SYSTEM INTERFACE ${OpenCV_INCLUDE_DIRS})
target_link_libraries(spheremap_third_party_opencv INTERFACE ${OpenCV_LIBS})
add_library(spheremap::opencv ALIAS spheremap_third_party_opencv)

# Ceres (pose-graph optimisation of the map builder).
add_library(spheremap_third_party_ceres INTERFACE)
target_link_libraries(spheremap_third_party_ceres INTERFACE Ceres::ceres)
add_library(spheremap::ceres ALIAS spheremap_third_party_ceres)

add_library(spheremap_third_party_draco INTERFACE)
if(TARGET draco::draco)
  target_link_libraries(spheremap_third_party_draco INTERFACE draco::draco)
else()
  target_link_libraries(spheremap_third_party_draco INTERFACE draco::draco_static)
endif()
add_library(spheremap::draco ALIAS spheremap_third_party_draco)

add_library(spheremap_third_party_zstd INTERFACE)
if(TARGET zstd::libzstd_shared)
  target_link_libraries(spheremap_third_party_zstd INTERFACE zstd::libzstd_shared)
else()
  target_link_libraries(spheremap_third_party_zstd INTERFACE zstd::libzstd_static)
endif()
add_library(spheremap::zstd ALIAS spheremap_third_party_zstd)

# gRPC + protobuf (libgrpc++-dev, protobuf-compiler-grpc): the wire API of spheremapd.
find_package(Protobuf REQUIRED)
find_package(gRPC CONFIG REQUIRED)
find_program(SPHEREMAP_PROTOC protoc REQUIRED)
find_program(SPHEREMAP_GRPC_CPP_PLUGIN grpc_cpp_plugin REQUIRED)
add_library(spheremap_third_party_grpc INTERFACE)
target_link_libraries(spheremap_third_party_grpc INTERFACE gRPC::grpc++ protobuf::libprotobuf)
add_library(spheremap::grpc ALIAS spheremap_third_party_grpc)
add_library(spheremap_third_party_grpc_server INTERFACE)
target_link_libraries(spheremap_third_party_grpc_server INTERFACE gRPC::grpc++ gRPC::grpc++_reflection)
add_library(spheremap::grpc_server ALIAS spheremap_third_party_grpc_server)

# libtorch (libtorch-dev): the place-recognition network (localizer/places), trained and run on
# the CPU. Only localizer/src/places/place_model.cc includes it.
find_package(Torch REQUIRED)
add_library(spheremap_third_party_torch INTERFACE)
target_link_libraries(spheremap_third_party_torch INTERFACE ${TORCH_LIBRARIES})
add_library(spheremap::torch ALIAS spheremap_third_party_torch)
