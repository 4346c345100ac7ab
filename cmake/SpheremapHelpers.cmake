# spheremap_add_library(NAME <name> SRCS ... [PUBLIC_LINK ...] [PRIVATE_LINK ...])
#   Creates target spheremap_<name> with alias spheremap::<name>. Public headers live in
#   <component>/include/<component>/, sources and tests beside each other in <component>/src/.
function(spheremap_add_library)
  cmake_parse_arguments(ARG "" "NAME" "SRCS;PUBLIC_LINK;PRIVATE_LINK" ${ARGN})
  add_library(spheremap_${ARG_NAME} ${ARG_SRCS})
  add_library(spheremap::${ARG_NAME} ALIAS spheremap_${ARG_NAME})
  target_include_directories(spheremap_${ARG_NAME} PUBLIC
    $<BUILD_INTERFACE:${CMAKE_CURRENT_SOURCE_DIR}/include>)
  target_link_libraries(spheremap_${ARG_NAME} PUBLIC ${ARG_PUBLIC_LINK} PRIVATE ${ARG_PRIVATE_LINK})
  spheremap_set_warnings(spheremap_${ARG_NAME})
endfunction()

# spheremap_add_test(NAME <module/name> SRCS ... [LINK ...] [NEEDS_SHARED_DATA])
#   One gtest executable per test file, registered with ctest as <module>/<name>.
#   NEEDS_SHARED_DATA: every case needs ../shared/data; ctest reports the test as skipped when
#   the data is absent (the cases print "SKIPPED: ../shared/data/...").
function(spheremap_add_test)
  cmake_parse_arguments(ARG "NEEDS_SHARED_DATA" "NAME" "SRCS;LINK" ${ARGN})
  if(NOT SPHEREMAP_BUILD_TESTS)
    return()
  endif()
  string(REPLACE "/" "_" target ${ARG_NAME})
  add_executable(${target} ${ARG_SRCS})
  target_link_libraries(${target} PRIVATE ${ARG_LINK} spheremap::testing)
  spheremap_set_warnings(${target})
  add_test(NAME ${ARG_NAME} COMMAND ${target})
  set_tests_properties(${ARG_NAME} PROPERTIES
    ENVIRONMENT "SPHEREMAP_SHARED_DATA=${CMAKE_SOURCE_DIR}/../shared/data;SPHEREMAP_BIN_DIR=${CMAKE_BINARY_DIR}"
    TIMEOUT 600)
  if(ARG_NEEDS_SHARED_DATA)
    set_tests_properties(${ARG_NAME} PROPERTIES SKIP_REGULAR_EXPRESSION "SKIPPED: ../shared/data")
  endif()
endfunction()

function(spheremap_set_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wno-unused-parameter)
  if(SPHEREMAP_WERROR)
    target_compile_options(${target} PRIVATE -Werror)
  endif()
  if(SPHEREMAP_ASAN)
    target_compile_options(${target} PRIVATE -fsanitize=address -fno-omit-frame-pointer)
    target_link_options(${target} PRIVATE -fsanitize=address)
  endif()
  if(SPHEREMAP_UBSAN)
    target_compile_options(${target} PRIVATE -fsanitize=undefined)
    target_link_options(${target} PRIVATE -fsanitize=undefined)
  endif()
  if(SPHEREMAP_TSAN)
    target_compile_options(${target} PRIVATE -fsanitize=thread)
    target_link_options(${target} PRIVATE -fsanitize=thread)
  endif()
endfunction()
