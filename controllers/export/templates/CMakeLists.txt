# CMakeLists.txt - the exported controller (written by gpcgen export; do not edit).
#   cmake -S . -B build && cmake --build build && ./build/closed_loop > log.csv
# Targets: @LIBRARY@ (static library: the loop, the model functions, the configuration) and
# closed_loop (the example: the closed loop against the generated plant, CSV log on stdout).
cmake_minimum_required(VERSION 3.13)
project(@PROJECT@ C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE)
  set(CMAKE_BUILD_TYPE Release)
endif()
set(CMAKE_C_FLAGS_RELEASE "-O2")

# the project's strict flags; every file of the folder compiles cleanly with them
set(GPCGEN_STRICT_FLAGS @STRICT_FLAGS@)

add_library(@LIBRARY@ STATIC
@LIBRARY_SOURCES@)
target_include_directories(@LIBRARY@ PUBLIC . gpcgen model)
target_compile_definitions(@LIBRARY@ PUBLIC @DEFINES@)
target_compile_options(@LIBRARY@ PRIVATE ${GPCGEN_STRICT_FLAGS})
target_link_libraries(@LIBRARY@ PUBLIC m)

add_executable(closed_loop
@EXAMPLE_SOURCES@)
target_include_directories(closed_loop PRIVATE example)
target_compile_options(closed_loop PRIVATE ${GPCGEN_STRICT_FLAGS})
target_link_libraries(closed_loop PRIVATE @LIBRARY@)
