# Workaround for a defect of the ros-jazzy-* wheels (docs/running.md, toolchain).
#
# The exported CMake targets `<pkg>__rosidl_generator_py` of std_msgs, geometry_msgs, ... carry the
# include directories of the machine that built the wheels (/opt/python/cp311-cp311/...). CMake's
# generate step then fails for every interface package that depends on them. This file is injected
# into every CMake project of the workspace through colcon defaults (-DCMAKE_PROJECT_INCLUDE=...). It
# defers to the end of the top-level CMakeLists, when all find_package() calls have created their
# imported targets, and points their include dirs at this Python's and this numpy's headers.
# Package files stay untouched; on a real ROS 2 install the targets are correct and this is a no-op
# apart from re-setting the same, valid, directories.

function(_btc_fix_rosidl_generator_py_includes)
  get_property(_targets DIRECTORY "${CMAKE_SOURCE_DIR}" PROPERTY IMPORTED_TARGETS)
  set(_bad "")
  foreach(_t IN LISTS _targets)
    if(_t MATCHES "__rosidl_generator_py$")
      get_target_property(_inc ${_t} INTERFACE_INCLUDE_DIRECTORIES)
      set(_stale FALSE)
      foreach(_d IN LISTS _inc)
        if(NOT EXISTS "${_d}")
          set(_stale TRUE)
        endif()
      endforeach()
      if(_stale)
        list(APPEND _bad ${_t})
      endif()
    endif()
  endforeach()
  if(NOT _bad)
    return()
  endif()
  find_package(Python3 REQUIRED COMPONENTS Interpreter Development NumPy)
  foreach(_t IN LISTS _bad)
    set_target_properties(${_t} PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${Python3_INCLUDE_DIRS};${Python3_NumPy_INCLUDE_DIRS}")
  endforeach()
  message(STATUS "btc: reset include dirs of ${_bad}")
endfunction()

cmake_language(DEFER DIRECTORY "${CMAKE_SOURCE_DIR}" CALL _btc_fix_rosidl_generator_py_includes)
