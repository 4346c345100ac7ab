spheremap_add_library(NAME localizer
  SRCS src/eval.cc src/run_io.cc src/odometry.cc src/reference.cc src/cpu_features.cc src/registration.cc src/registration_kernels_avx2.cc src/relocalise.cc src/undistort.cc src/view_synthesis.cc src/mapping/build_gt.cc src/mapping/pose_graph.cc src/mapping/loop_detector.cc src/mapping/builder.cc src/mapping/rig_stitch.cc src/vo/stereo_vo.cc src/vo/stereo_sequence.cc src/geometry/absolute_orientation.cc
       src/tracking/tracker.cc src/tracking/map_reference_source.cc
       src/synth/route.cc src/synth/world.cc src/synth/runs.cc src/synth/ins.cc
  PUBLIC_LINK spheremap::core spheremap::mapstore Eigen3::Eigen
  PRIVATE_LINK spheremap::opencv spheremap::ceres OpenMP::OpenMP_CXX Threads::Threads)

# Place recognition in two libraries, so that only what ranks places with the network links
# libtorch. places_core (torch-free): the candidate vocabulary, verification by dense registration,
# sequence voting and relocalisation, the synthesised views and appearance signatures; the client
# library and anything that verifies a server's candidates need no more.
spheremap_add_library(NAME places_core
  SRCS src/places/candidate.cc src/places/candidate_verifier.cc src/places/place_scoring.cc src/places/place_sequence.cc src/places/sequence_relocaliser.cc src/places/tracking_relocaliser.cc
       src/places/place_views.cc src/places/view_signature.cc
  PUBLIC_LINK spheremap::localizer spheremap::mapstore Eigen3::Eigen
  PRIVATE_LINK spheremap::opencv OpenMP::OpenMP_CXX)
# places (Bag et al., on libtorch): the CNN per tile group, its training, the descriptor index and
# the recogniser that ranks places, and the map-file relocaliser over them.
spheremap_add_library(NAME places
  SRCS src/places/place_model.cc src/places/place_index.cc src/places/place_training.cc
       src/places/place_recognizer.cc src/places/map_relocaliser.cc
  PUBLIC_LINK spheremap::places_core spheremap::localizer spheremap::mapstore Eigen3::Eigen
  PRIVATE_LINK spheremap::opencv spheremap::torch OpenMP::OpenMP_CXX)

# The saliency order's per-row key loops compare floats that may be NaN (unknown depth): without
# this GCC keeps them scalar in case a comparison traps (nothing here reads FP exception flags).
set_source_files_properties(src/reference.cc PROPERTIES COMPILE_OPTIONS "-fno-trapping-math")

spheremap_add_test(NAME localizer/eval_test SRCS src/eval_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/run_io_test SRCS src/run_io_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/reference_test SRCS src/reference_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/registration_test SRCS src/registration_test.cc LINK spheremap::localizer)
# The same two on the baseline paths: the saliency order's and the registration's AVX2 code is
# picked at run time, so without this their SSE2 / scalar paths would run only on CPUs without AVX2.
if(SPHEREMAP_BUILD_TESTS)
  foreach(t reference_test registration_test)
    add_test(NAME localizer/${t}_no_simd COMMAND localizer_${t})
    set_tests_properties(localizer/${t}_no_simd PROPERTIES
      ENVIRONMENT "SPHEREMAP_NO_SIMD=1;SPHEREMAP_SHARED_DATA=${CMAKE_SOURCE_DIR}/../shared/data;SPHEREMAP_BIN_DIR=${CMAKE_BINARY_DIR}"
      TIMEOUT 600)
  endforeach()
endif()
spheremap_add_test(NAME localizer/relocalise_test SRCS src/relocalise_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/undistort_test SRCS src/undistort_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/synth_world_test SRCS src/synth/world_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/synth_ins_test SRCS src/synth/ins_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/absolute_orientation_test SRCS src/geometry/absolute_orientation_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/pose_graph_test SRCS src/mapping/pose_graph_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/builder_test SRCS src/mapping/builder_test.cc LINK spheremap::localizer spheremap::testing)
spheremap_add_test(NAME localizer/view_synthesis_test SRCS src/view_synthesis_test.cc LINK spheremap::localizer)
spheremap_add_test(NAME localizer/rig_stitch_test SRCS src/mapping/rig_stitch_test.cc LINK spheremap::localizer spheremap::testing)
spheremap_add_test(NAME localizer/stereo_vo_test SRCS src/vo/stereo_vo_test.cc LINK spheremap::localizer spheremap::testing)
set_tests_properties(localizer/builder_test PROPERTIES PROCESSORS 2)
spheremap_add_test(NAME localizer/places_test SRCS src/places/places_test.cc LINK spheremap::places)
set_tests_properties(localizer/places_test PROPERTIES PROCESSORS 2)
# The signatures' dot product on its baseline path too (its AVX2 one is picked at run time).
if(SPHEREMAP_BUILD_TESTS)
  add_test(NAME localizer/places_test_signatures_no_simd COMMAND localizer_places_test --gtest_filter=ViewSignature.*)
  set_tests_properties(localizer/places_test_signatures_no_simd PROPERTIES ENVIRONMENT "SPHEREMAP_NO_SIMD=1" TIMEOUT 120)
endif()
spheremap_add_test(NAME localizer/place_sequence_test SRCS src/places/place_sequence_test.cc LINK spheremap::places_core)
spheremap_add_test(NAME localizer/place_scoring_test SRCS src/places/place_scoring_test.cc LINK spheremap::places_core)
spheremap_add_test(NAME localizer/tracking_relocaliser_test SRCS src/places/tracking_relocaliser_test.cc LINK spheremap::places_core)
spheremap_add_test(NAME localizer/map_reference_source_test SRCS src/tracking/map_reference_source_test.cc LINK spheremap::localizer)
