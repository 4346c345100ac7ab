# libFuzzer targets (scripts/fuzz.sh builds this tree with clang and runs each for a bounded time).
# Every target takes untrusted bytes the way the server or a reader does and must never crash,
# hang or allocate past the caps (libFuzzer's -rss_limit_mb and -malloc_limit_mb catch it).
function(spheremap_add_fuzzer name)
  add_executable(${name} ${name}.cc)
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  set_target_properties(${name} PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
endfunction()

spheremap_add_fuzzer(fuzz_blob spheremap::mapstore)
spheremap_add_fuzzer(fuzz_sphere_blob spheremap::mapstore)
spheremap_add_fuzzer(fuzz_png spheremap::core)
target_include_directories(fuzz_png PRIVATE ${CMAKE_SOURCE_DIR}/core/src)
spheremap_add_fuzzer(fuzz_draco spheremap::mapstore)
spheremap_add_fuzzer(fuzz_tokens spheremap::server_core)
target_include_directories(fuzz_tokens PRIVATE ${CMAKE_SOURCE_DIR}/server/src)
# The run readers compiled in from localizer/ (run_io.cc needs only core and mapstore's types).
add_executable(fuzz_run_readers fuzz_run_readers.cc ${CMAKE_SOURCE_DIR}/localizer/src/run_io.cc)
target_include_directories(fuzz_run_readers PRIVATE ${CMAKE_SOURCE_DIR}/localizer/include)
target_link_libraries(fuzz_run_readers PRIVATE spheremap::mapstore)
target_link_options(fuzz_run_readers PRIVATE -fsanitize=fuzzer)
set_target_properties(fuzz_run_readers PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/fuzz)
spheremap_add_fuzzer(fuzz_proto spheremap::proto)
spheremap_add_fuzzer(fuzz_requests spheremap::server_requests)
target_include_directories(fuzz_requests PRIVATE ${CMAKE_SOURCE_DIR}/server/src)
spheremap_add_fuzzer(fuzz_web_requests spheremap::web_requests)
target_include_directories(fuzz_web_requests PRIVATE ${CMAKE_SOURCE_DIR}/web/src)
