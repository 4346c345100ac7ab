# server/: spheremapd, the gRPC map server (library spheremap::server + a thin main).
# The torch-free pieces a client tool also needs: the maps folder's names and the tokens
# (`spheremap token create`, `spheremap check`).
spheremap_add_library(NAME server_core
  SRCS src/map_registry.cc src/auth.cc src/listen_address.cc
  PUBLIC_LINK spheremap::mapstore
  PRIVATE_LINK OpenSSL::Crypto absl::strings)
# The validation of every request and the stream planner: pure functions over the wire messages,
# in the fuzz tree too (fuzz/fuzz_requests.cc).
spheremap_add_library(NAME server_requests
  SRCS src/request_checks.cc src/stream_planner.cc
  PUBLIC_LINK spheremap::proto spheremap::mapstore spheremap::core)
if(SPHEREMAP_FUZZERS)
  return()  # the fuzz tree needs only server_core (tokens, --listen) and server_requests
endif()
spheremap_add_library(NAME server
  SRCS src/worker_pool.cc src/sphere_payload.cc src/map_service.cc
       src/stream_spheres.cc src/ingest.cc src/map_server.cc
  PUBLIC_LINK spheremap::server_core spheremap::server_requests spheremap::mapstore spheremap::proto
  PRIVATE_LINK spheremap::localizer spheremap::places spheremap::grpc_server Threads::Threads)

add_executable(spheremapd main.cc)
target_link_libraries(spheremapd PRIVATE spheremap::server spheremap::support CLI11::CLI11 spdlog::spdlog)
spheremap_set_warnings(spheremapd)
set_target_properties(spheremapd PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

spheremap_add_test(NAME server/request_checks_test SRCS src/request_checks_test.cc LINK spheremap::server_requests)
spheremap_add_test(NAME server/worker_pool_test SRCS src/worker_pool_test.cc LINK spheremap::server)
spheremap_add_test(NAME server/stream_planner_test SRCS src/stream_planner_test.cc LINK spheremap::server)
spheremap_add_test(NAME server/map_server_test SRCS src/map_server_test.cc
                   LINK spheremap::server spheremap::client spheremap::proto spheremap::grpc_server spheremap::localizer spheremap::places
                        SQLite::SQLite3 spheremap::synthetic_street)
spheremap_add_test(NAME server/security_test SRCS src/security_test.cc
                   LINK spheremap::server spheremap::client spheremap::proto spheremap::grpc_server)
spheremap_add_test(NAME server/replicas_test SRCS src/replicas_test.cc
                   LINK spheremap::server spheremap::client spheremap::mapstore spheremap::pg_cluster)
spheremap_add_test(NAME server/blob_cache_test SRCS src/blob_cache_test.cc LINK spheremap::server)
