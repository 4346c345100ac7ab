# support/: what the binaries share and the libraries never use (process-wide tuning).
add_library(spheremap_support INTERFACE)
add_library(spheremap::support ALIAS spheremap_support)
target_include_directories(spheremap_support INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(spheremap_support INTERFACE absl::synchronization)

spheremap_add_test(NAME support/log_escape_test SRCS log_escape_test.cc LINK spheremap::support nlohmann_json::nlohmann_json)
