# proto/: spheremap.v1 messages and services, compiled with Debian's protoc and grpc_cpp_plugin
# into spheremap::proto, together with the conversions to and from mapstore types.
set(_proto_src ${CMAKE_CURRENT_SOURCE_DIR}/spheremap/v1/map_service.proto)
set(_gen ${CMAKE_CURRENT_BINARY_DIR}/gen)
set(_gen_files
  ${_gen}/spheremap/v1/map_service.pb.cc ${_gen}/spheremap/v1/map_service.pb.h
  ${_gen}/spheremap/v1/map_service.grpc.pb.cc ${_gen}/spheremap/v1/map_service.grpc.pb.h)
add_custom_command(
  OUTPUT ${_gen_files}
  COMMAND ${CMAKE_COMMAND} -E make_directory ${_gen}
  COMMAND ${SPHEREMAP_PROTOC} --proto_path=${CMAKE_CURRENT_SOURCE_DIR} --cpp_out=${_gen}
          --grpc_out=${_gen} --plugin=protoc-gen-grpc=${SPHEREMAP_GRPC_CPP_PLUGIN} ${_proto_src}
  DEPENDS ${_proto_src}
  COMMENT "protoc spheremap/v1/map_service.proto")

spheremap_add_library(NAME proto
  SRCS ${_gen}/spheremap/v1/map_service.pb.cc ${_gen}/spheremap/v1/map_service.grpc.pb.cc src/convert.cc src/blob_chunks.cc
  PUBLIC_LINK spheremap::mapstore spheremap::grpc)
target_include_directories(spheremap_proto SYSTEM PUBLIC $<BUILD_INTERFACE:${_gen}>)
# Generated code is not ours to warn about.
set_source_files_properties(${_gen}/spheremap/v1/map_service.pb.cc ${_gen}/spheremap/v1/map_service.grpc.pb.cc
  PROPERTIES COMPILE_OPTIONS "-w")

spheremap_add_test(NAME proto/convert_test SRCS src/convert_test.cc LINK spheremap::proto)
spheremap_add_test(NAME proto/blob_chunks_test SRCS src/blob_chunks_test.cc LINK spheremap::proto)
