cmake_minimum_required(VERSION 3.25)
project(spheremap VERSION 0.1.0 LANGUAGES CXX)

# spheremap: a map database service for visual localisation.
# Every dependency is a Debian 12 package (scripts/install-deps.sh); nothing is downloaded.

option(SPHEREMAP_BUILD_TESTS "Build the unit and end-to-end tests" ON)
option(SPHEREMAP_BUILD_BENCHMARKS "Build the Google Benchmark cases" ON)
option(SPHEREMAP_WERROR "Treat warnings as errors" OFF)
option(SPHEREMAP_ASAN "Build with AddressSanitizer" OFF)
option(SPHEREMAP_UBSAN "Build with UndefinedBehaviorSanitizer" OFF)
option(SPHEREMAP_TSAN "Build with ThreadSanitizer" OFF)
# A tree of libFuzzer targets only (clang; scripts/fuzz.sh): core and mapstore instrumented for
# coverage with AddressSanitizer and UBSan, and fuzz/'s targets.
option(SPHEREMAP_FUZZERS "Build only the libFuzzer targets (needs clang)" OFF)

if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
set(CMAKE_POSITION_INDEPENDENT_CODE ON)

list(APPEND CMAKE_MODULE_PATH ${CMAKE_CURRENT_SOURCE_DIR}/cmake)
include(SpheremapHelpers)
include(SpheremapDependencies)

if(SPHEREMAP_BUILD_TESTS)
  enable_testing()
endif()

# The release every binary's --version names.
add_compile_definitions(SPHEREMAP_VERSION="${PROJECT_VERSION}")

if(SPHEREMAP_FUZZERS)
  add_compile_options(-fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=undefined -fno-omit-frame-pointer -g)
  add_link_options(-fsanitize=address,undefined)
  add_subdirectory(support)
  add_subdirectory(core)
  add_subdirectory(mapstore)
  add_subdirectory(proto)
  add_subdirectory(server)
  add_subdirectory(web)
  add_subdirectory(fuzz)
  return()
endif()

add_subdirectory(support)
add_subdirectory(core)
add_subdirectory(mapstore)
add_subdirectory(localizer)
add_subdirectory(proto)
add_subdirectory(server)
add_subdirectory(client)
add_subdirectory(web)
if(SPHEREMAP_BUILD_TESTS)
  add_subdirectory(tests)
endif()
