# web/: the map inspector in the browser. spheremap::web (the HTTP side: cpp-httplib, the JSON API
# over MapClient, channel images) and spheremap-web (a thin main); the page in web/app (three.js,
# Vite), built into ${CMAKE_BINARY_DIR}/share/spheremap/web when its npm packages are installed (scripts/build.sh
# runs `npm ci` first; no download at build time).
# What a browser sends, parsed: pure functions, in the fuzz tree too (fuzz/fuzz_web_requests.cc).
spheremap_add_library(NAME web_requests SRCS src/request_parse.cc PUBLIC_LINK spheremap::core)
if(SPHEREMAP_FUZZERS)
  return()
endif()
find_package(nlohmann_json REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(HTTPLIB REQUIRED IMPORTED_TARGET cpp-httplib)  # Debian: libcpp-httplib-dev (TLS on)

spheremap_add_library(NAME web
  SRCS src/api.cc src/images.cc src/http_server.cc
  PUBLIC_LINK spheremap::client spheremap::core spheremap::web_requests
  PRIVATE_LINK spheremap::server_core spheremap::mapstore spheremap::opencv nlohmann_json::nlohmann_json PkgConfig::HTTPLIB
               Threads::Threads)

# Not build/web: that is this folder's binary directory (vite empties its output folder).
set(SPHEREMAP_WEB_ROOT ${CMAKE_BINARY_DIR}/share/spheremap/web)
add_executable(spheremap-web main.cc)
target_link_libraries(spheremap-web PRIVATE spheremap::web spheremap::server_core CLI11::CLI11 spdlog::spdlog)
target_compile_definitions(spheremap-web PRIVATE SPHEREMAP_WEB_ROOT="${SPHEREMAP_WEB_ROOT}")
spheremap_set_warnings(spheremap-web)
set_target_properties(spheremap-web PROPERTIES RUNTIME_OUTPUT_DIRECTORY ${CMAKE_BINARY_DIR}/bin)

# The page: vite build of web/app into build/share/spheremap/web (needs web/app/node_modules from `npm ci`).
find_program(SPHEREMAP_NPM npm)
file(GLOB SPHEREMAP_WEB_APP_SRCS CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/app/src/*
     ${CMAKE_CURRENT_SOURCE_DIR}/app/index.html ${CMAKE_CURRENT_SOURCE_DIR}/app/vite.config.js
     ${CMAKE_CURRENT_SOURCE_DIR}/app/package.json)
if(SPHEREMAP_NPM AND EXISTS ${CMAKE_CURRENT_SOURCE_DIR}/app/node_modules/.bin/vite)
  add_custom_command(
    OUTPUT ${SPHEREMAP_WEB_ROOT}/index.html
    COMMAND ${SPHEREMAP_NPM} run --silent build -- --outDir ${SPHEREMAP_WEB_ROOT} --emptyOutDir
    WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/app
    DEPENDS ${SPHEREMAP_WEB_APP_SRCS}
    COMMENT "Building the inspector's page (vite build -> build/share/spheremap/web)")
  add_custom_target(web_app ALL DEPENDS ${SPHEREMAP_WEB_ROOT}/index.html)
else()
  message(STATUS "web/app/node_modules missing: the inspector's page is not built (run `npm ci` in web/app)")
endif()

spheremap_add_test(NAME web/api_test SRCS src/api_test.cc
                   LINK spheremap::web spheremap::server spheremap::client spheremap::mapstore
                        spheremap::opencv spheremap::synthetic_street)
target_link_libraries(web_api_test PRIVATE PkgConfig::HTTPLIB)

# The page in a real browser (Debian's chromium, headless, playwright-core): it fails, saying what is
# missing, when node, the npm packages, the page or chromium are not there; it never skips.
if(SPHEREMAP_BUILD_TESTS)
  find_program(SPHEREMAP_NODE node)
  if(SPHEREMAP_NODE)
    add_test(NAME web/inspector_browser_test COMMAND ${SPHEREMAP_NODE} test/inspector_browser_test.mjs
             WORKING_DIRECTORY ${CMAKE_CURRENT_SOURCE_DIR}/app)
  else()
    add_test(NAME web/inspector_browser_test
             COMMAND sh -c "echo 'node not found: scripts/install-deps.sh installs Node.js and npm'; exit 1")
  endif()
  set_tests_properties(web/inspector_browser_test PROPERTIES
    ENVIRONMENT "SPHEREMAP_BIN_DIR=${CMAKE_BINARY_DIR};SPHEREMAP_ARTIFACTS=${CMAKE_BINARY_DIR}/test-artifacts/inspector"
    TIMEOUT 600)
endif()
