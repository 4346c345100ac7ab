# support/: what the binaries share and the libraries never use (process-wide tuning).
add_library(spheremap_support INTERFACE)
add_library(spheremap::support ALIAS spheremap_support)
target_include_directories(spheremap_support INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(spheremap_support INTERFACE absl::synchronization)

spheremap_add_test(NAME support/log_escape_test SRCS log_escape_test.cc LINK spheremap::support nlohmann_json::nlohmann_json)

# The shaped loopback link of the tests and benchmarks (rate, delay, loss; include/support/link_proxy.h).
if(SPHEREMAP_FUZZERS)
  return()
endif()
add_library(spheremap_link_proxy STATIC src/link_proxy.cc)
add_library(spheremap::link_proxy ALIAS spheremap_link_proxy)
target_include_directories(spheremap_link_proxy PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(spheremap_link_proxy PUBLIC spheremap::core PRIVATE Threads::Threads)
spheremap_set_warnings(spheremap_link_proxy)
spheremap_add_test(NAME support/link_proxy_test SRCS link_proxy_test.cc LINK spheremap::link_proxy)

# The throwaway PostgreSQL cluster of the tests and benchmarks (include/support/pg_cluster.h).
add_library(spheremap_pg_cluster STATIC src/pg_cluster.cc)
add_library(spheremap::pg_cluster ALIAS spheremap_pg_cluster)
target_include_directories(spheremap_pg_cluster PUBLIC $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(spheremap_pg_cluster PUBLIC spheremap::core)
spheremap_set_warnings(spheremap_pg_cluster)
spheremap_add_test(NAME support/pg_cluster_test SRCS pg_cluster_test.cc LINK spheremap::pg_cluster PkgConfig::libpq)
