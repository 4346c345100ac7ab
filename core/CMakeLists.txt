# core/: the base layer, the vocabulary every other layer shares: Status/Result, the plain types
# (poses, camera models, images, boxes), SE(3), projection Jacobians, image operations and image
# files (RGB, depth, PNG). It depends on no other spheremap library.
spheremap_add_library(NAME core
  SRCS src/types.cc src/camera.cc src/image.cc src/image_io.cc src/image_header.cc src/file_io.cc src/png_reader.cc
       src/path_nearest.cc
  PUBLIC_LINK absl::status absl::statusor Eigen3::Eigen
  PRIVATE_LINK spheremap::opencv PkgConfig::OpenEXR PkgConfig::PNG PkgConfig::deflate PkgConfig::jpeg PkgConfig::webp)
# The depth loader's conversion compares floats that may be NaN (unknown depth): without this GCC
# keeps the loop scalar in case a comparison traps (nothing here reads FP exception flags).
set_source_files_properties(src/image_io.cc PROPERTIES COMPILE_OPTIONS "-fno-trapping-math")

spheremap_add_test(NAME core/path_nearest_test SRCS src/path_nearest_test.cc LINK spheremap::core)
spheremap_add_test(NAME core/se3_test SRCS src/se3_test.cc LINK spheremap::core)
spheremap_add_test(NAME core/camera_test SRCS src/camera_test.cc LINK spheremap::core)
spheremap_add_test(NAME core/png_reader_test SRCS src/png_reader_test.cc LINK spheremap::core spheremap::opencv PkgConfig::PNG)
spheremap_add_test(NAME core/image_header_test SRCS src/image_header_test.cc LINK spheremap::core spheremap::opencv)
