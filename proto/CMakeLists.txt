# proto/: the spheremap.v1 wire API (messages and MapService), compiled with Debian's protoc and
# grpc_cpp_plugin into spheremap::proto, together with the conversions to and from mapstore and
# place types and the blob chunker; and the benchmark-only echo service (spheremap::bench_proto).
set(_gen ${CMAKE_CURRENT_BINARY_DIR}/gen)

# spheremap_protoc(<name> <path under proto/>): generated .pb.cc and .grpc.pb.cc of one file, in
# <name>_SRCS.
function(spheremap_protoc name rel)
  get_filename_component(dir ${rel} DIRECTORY)
  get_filename_component(stem ${rel} NAME_WE)
  set(out ${_gen}/${dir}/${stem}.pb.cc ${_gen}/${dir}/${stem}.pb.h ${_gen}/${dir}/${stem}.grpc.pb.cc
          ${_gen}/${dir}/${stem}.grpc.pb.h)
  add_custom_command(
    OUTPUT ${out}
    COMMAND ${CMAKE_COMMAND} -E make_directory ${_gen}
    COMMAND ${SPHEREMAP_PROTOC} --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${_gen}
            --grpc_out=${_gen} --plugin=protoc-gen-grpc=${SPHEREMAP_GRPC_CPP_PLUGIN} ${CMAKE_CURRENT_SOURCE_DIR}/${rel}
    DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/${rel}
    COMMENT "protoc ${rel}")
  set(srcs ${_gen}/${dir}/${stem}.pb.cc ${_gen}/${dir}/${stem}.grpc.pb.cc)
  # Generated code is not ours to warn about.
  set_source_files_properties(${srcs} PROPERTIES COMPILE_OPTIONS "-w")
  set(${name}_SRCS ${srcs} PARENT_SCOPE)
endfunction()

spheremap_protoc(map_service spheremap/v1/map_service.proto)
if(SPHEREMAP_FUZZERS)
  # The fuzz tree has no localizer: convert.h uses localizer/places/candidate.h, a header of plain
  # types, only.
  spheremap_add_library(NAME proto
    SRCS ${map_service_SRCS} src/convert.cc src/blob_chunks.cc
    PUBLIC_LINK spheremap::mapstore spheremap::grpc)
  target_include_directories(spheremap_proto SYSTEM PUBLIC $<BUILD_INTERFACE:${_gen}>)
  target_include_directories(spheremap_proto PUBLIC ${CMAKE_SOURCE_DIR}/localizer/include)
  return()
endif()
spheremap_add_library(NAME proto
  SRCS ${map_service_SRCS} src/convert.cc src/blob_chunks.cc
  PUBLIC_LINK spheremap::mapstore spheremap::places_core spheremap::grpc)
target_include_directories(spheremap_proto SYSTEM PUBLIC $<BUILD_INTERFACE:${_gen}>)

spheremap_protoc(echo spheremap/bench/v1/echo.proto)
add_library(spheremap_bench_proto STATIC ${echo_SRCS})
add_library(spheremap::bench_proto ALIAS spheremap_bench_proto)
target_include_directories(spheremap_bench_proto SYSTEM PUBLIC $<BUILD_INTERFACE:${_gen}>)
target_link_libraries(spheremap_bench_proto PUBLIC spheremap::grpc)

spheremap_add_test(NAME proto/convert_test SRCS src/convert_test.cc LINK spheremap::proto)
spheremap_add_test(NAME proto/blob_chunks_test SRCS src/blob_chunks_test.cc LINK spheremap::proto)
