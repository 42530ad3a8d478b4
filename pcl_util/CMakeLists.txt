# pcl_util: the original's small PCL programs (CloudSOR, CloudRegistrator, CreateVisFile,
# PointCloudSubsampler, MeshTriangulator, NormalsTransfer), run by rdc when --pcl_util points
# to this build folder. See docs/pcl_util.md.
#
#   cmake -S pcl_util -B pcl_util/build && cmake --build pcl_util/build -j2
cmake_minimum_required(VERSION 3.16)
# C too: Debian's VTK (which PCL's CMake files load) needs MPI::MPI_C.
project(pcl_util LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# Debian 12's libpcl-dev is PCL 1.13, Ubuntu 22.04's 1.12.
find_package(PCL 1.12 REQUIRED COMPONENTS
  common io kdtree search features filters registration surface)
find_package(OpenMP)

add_library(pcl_util_common STATIC src/common.cpp)
target_include_directories(pcl_util_common PUBLIC ${PCL_INCLUDE_DIRS})
target_compile_definitions(pcl_util_common PUBLIC ${PCL_DEFINITIONS})
target_link_libraries(pcl_util_common PUBLIC ${PCL_LIBRARIES})
if(OpenMP_CXX_FOUND)
  target_link_libraries(pcl_util_common PUBLIC OpenMP::OpenMP_CXX)
endif()
target_compile_options(pcl_util_common PUBLIC -Wall -Wextra)

foreach(program CloudSOR CloudRegistrator CreateVisFile PointCloudSubsampler MeshTriangulator
                NormalsTransfer)
  string(REGEX REPLACE "([a-z])([A-Z])" "\\1_\\2" source ${program})
  string(TOLOWER ${source} source)
  add_executable(${program} src/${source}.cpp)
  target_link_libraries(${program} PRIVATE pcl_util_common)
endforeach()
