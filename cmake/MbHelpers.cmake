# One helper per target kind (after COLMAP's CMakeHelper.cmake).
#
# Headers are included as "<module>/<file>.h" relative to the source root, so a
# module can only reach a sibling through the sibling's target (and its public
# headers), which keeps the dependency direction explicit in CMake.

include(GNUInstallDirs)

set(MB_WARNING_FLAGS -Wall -Wextra -Wpedantic -Wshadow -Wnon-virtual-dtor)
# Where the libraries' headers go when installed: include/mirrorball/<module>/<file>.h,
# so that users include them exactly as the sources do.
set(MB_INSTALL_INCLUDEDIR "${CMAKE_INSTALL_INCLUDEDIR}/mirrorball")

# A static library of one module. Installed with its headers and exported as
# mirrorball::NAME (docs/installation.md) unless NO_INSTALL is given.
function(mb_add_library NAME)
  cmake_parse_arguments(ARG "NO_INSTALL" "" "SRCS;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  add_library(${NAME} STATIC ${ARG_SRCS})
  target_include_directories(${NAME} PUBLIC
    "$<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>"
    "$<BUILD_INTERFACE:${PROJECT_BINARY_DIR}/generated>"
    "$<INSTALL_INTERFACE:${MB_INSTALL_INCLUDEDIR}>")
  target_link_libraries(${NAME} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE ${ARG_PRIVATE_DEPS})
  target_compile_options(${NAME} PRIVATE ${MB_WARNING_FLAGS} $<$<BOOL:${MB_WERROR}>:-Werror>)
  if(NOT ARG_NO_INSTALL)
    install(TARGETS ${NAME} EXPORT mirrorballTargets
      ARCHIVE DESTINATION "${CMAKE_INSTALL_LIBDIR}")
    file(RELATIVE_PATH module "${PROJECT_SOURCE_DIR}" "${CMAKE_CURRENT_SOURCE_DIR}")
    install(DIRECTORY "${CMAKE_CURRENT_SOURCE_DIR}/"
      DESTINATION "${MB_INSTALL_INCLUDEDIR}/${module}"
      FILES_MATCHING PATTERN "*.h"
      PATTERN "*_test*" EXCLUDE PATTERN "test_*" EXCLUDE)
  endif()
endfunction()

# A GoogleTest executable; every TEST becomes its own CTest entry. It links
# the scratch folders of tests/scratch_dir.h.
function(mb_add_test NAME)
  if(NOT MB_BUILD_TESTS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS;LABELS" ${ARGN})
  add_executable(${NAME} ${ARG_SRCS})
  target_link_libraries(${NAME} PRIVATE ${ARG_DEPS} mb_test_scratch GTest::gtest GTest::gtest_main)
  target_compile_options(${NAME} PRIVATE ${MB_WARNING_FLAGS})
  target_compile_definitions(${NAME} PRIVATE
    MB_TEST_DATA_DIR="${MB_TEST_DATA_DIR}"
    MB_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    MB_BINARY_DIR="${PROJECT_BINARY_DIR}")
  gtest_discover_tests(${NAME} DISCOVERY_TIMEOUT 60
    PROPERTIES LABELS "${ARG_LABELS}")
endfunction()

function(mb_add_benchmark NAME)
  if(NOT MB_BUILD_BENCHMARKS)
    return()
  endif()
  cmake_parse_arguments(ARG "" "" "SRCS;DEPS" ${ARGN})
  add_executable(${NAME} ${ARG_SRCS})
  target_link_libraries(${NAME} PRIVATE ${ARG_DEPS} benchmark::benchmark)
  target_compile_options(${NAME} PRIVATE ${MB_WARNING_FLAGS})
endfunction()
