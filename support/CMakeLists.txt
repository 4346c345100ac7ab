# support/: what the binaries share and the libraries never use (process-wide tuning).
add_library(spheremap_support INTERFACE)
add_library(spheremap::support ALIAS spheremap_support)
target_include_directories(spheremap_support INTERFACE $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
target_link_libraries(spheremap_support INTERFACE absl::synchronization)
