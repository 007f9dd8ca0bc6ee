cmake_minimum_required(VERSION 3.16)
project(dct_interfaces C CXX)

# Builds the same way in a colcon workspace on a normal ROS 2 install and, through ./setup.sh,
# with plain CMake against the ROS 2 wheels from PyPI installed in .venv.

find_package(ament_cmake REQUIRED)
find_package(rosidl_default_generators REQUIRED)
find_package(builtin_interfaces REQUIRED)
find_package(std_msgs REQUIRED)

file(GLOB _dct_msg_files RELATIVE "${CMAKE_CURRENT_SOURCE_DIR}" CONFIGURE_DEPENDS
  "${CMAKE_CURRENT_SOURCE_DIR}/msg/*.msg")
list(SORT _dct_msg_files)
if(NOT _dct_msg_files)
  message(FATAL_ERROR "dct_interfaces: no msg/*.msg files found")
endif()

rosidl_generate_interfaces(${PROJECT_NAME}
  ${_dct_msg_files}
  DEPENDENCIES builtin_interfaces std_msgs
)

# Wheel workaround (see shared notes, gotcha 1). The ROS 2 wheels from PyPI export imported
# targets such as builtin_interfaces::builtin_interfaces__rosidl_generator_py whose
# INTERFACE_INCLUDE_DIRECTORIES name the include directories of the machine the wheel was built
# on (/opt/python/cp311-cp311/...). CMake refuses such targets at generate time. Here, and only
# for an imported target that names a directory that does not exist, the missing entries are
# replaced by this machine's Python and NumPy include directories. A normal ROS 2 install has
# no missing entries, so nothing is changed there.
function(_dct_repair_imported_include_dirs)
  set(_targets "")
  get_directory_property(_imported IMPORTED_TARGETS)   # CMake >= 3.21
  list(APPEND _targets ${_imported})
  foreach(_pkg builtin_interfaces std_msgs)            # older CMake: the known suspects
    list(APPEND _targets "${_pkg}::${_pkg}__rosidl_generator_py")
  endforeach()
  list(REMOVE_DUPLICATES _targets)

  set(_replacement "")
  if(Python3_INCLUDE_DIRS)
    list(APPEND _replacement ${Python3_INCLUDE_DIRS})
  endif()
  if(Python3_NumPy_INCLUDE_DIRS)
    list(APPEND _replacement ${Python3_NumPy_INCLUDE_DIRS})
  endif()

  foreach(_target IN LISTS _targets)
    if(NOT TARGET "${_target}")
      continue()
    endif()
    get_target_property(_type "${_target}" TYPE)
    if(_type STREQUAL "INTERFACE_LIBRARY" AND CMAKE_VERSION VERSION_LESS 3.19)
      continue()
    endif()
    get_target_property(_dirs "${_target}" INTERFACE_INCLUDE_DIRECTORIES)
    if(NOT _dirs)
      continue()
    endif()
    set(_kept "")
    set(_missing "")
    foreach(_dir IN LISTS _dirs)
      # generator expressions and existing directories stay as they are
      if(_dir MATCHES "\\$<" OR EXISTS "${_dir}")
        list(APPEND _kept "${_dir}")
      else()
        list(APPEND _missing "${_dir}")
      endif()
    endforeach()
    if(_missing)
      list(APPEND _kept ${_replacement})
      list(REMOVE_DUPLICATES _kept)
      set_target_properties("${_target}" PROPERTIES INTERFACE_INCLUDE_DIRECTORIES "${_kept}")
      message(STATUS "dct_interfaces: ${_target}: replaced missing include directories "
                     "${_missing} with ${_replacement}")
    endif()
  endforeach()
endfunction()
_dct_repair_imported_include_dirs()

ament_export_dependencies(rosidl_default_runtime)
ament_package()
