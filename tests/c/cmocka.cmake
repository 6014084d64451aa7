# Find cmocka for the C unit tests: its CMake package (Debian's libcmocka-dev
# 1.1.x sets CMOCKA_INCLUDE_DIR/CMOCKA_LIBRARIES; newer releases export
# cmocka::cmocka), else pkg-config. Sets TWIP_CMOCKA_FOUND and, when found,
# the imported target twip_cmocka; TWIP_CMOCKA_WHY says why not.
set(TWIP_CMOCKA_FOUND OFF)
set(TWIP_CMOCKA_WHY "; cmocka not found: apt-get install libcmocka-dev")
if(NOT TARGET twip_cmocka)
  find_package(cmocka CONFIG QUIET)
  if(TARGET cmocka::cmocka)
    add_library(twip_cmocka INTERFACE IMPORTED)
    set_target_properties(twip_cmocka PROPERTIES INTERFACE_LINK_LIBRARIES cmocka::cmocka)
  elseif(cmocka_FOUND AND CMOCKA_LIBRARIES AND EXISTS "${CMOCKA_INCLUDE_DIR}/cmocka.h")
    add_library(twip_cmocka INTERFACE IMPORTED)
    set_target_properties(twip_cmocka PROPERTIES
      INTERFACE_INCLUDE_DIRECTORIES "${CMOCKA_INCLUDE_DIR}"
      INTERFACE_LINK_LIBRARIES "${CMOCKA_LIBRARIES}")
  else()
    find_package(PkgConfig QUIET)
    if(PKG_CONFIG_FOUND)
      pkg_check_modules(TWIP_PC_CMOCKA QUIET IMPORTED_TARGET cmocka)
      if(TWIP_PC_CMOCKA_FOUND)
        add_library(twip_cmocka INTERFACE IMPORTED)
        set_target_properties(twip_cmocka PROPERTIES INTERFACE_LINK_LIBRARIES PkgConfig::TWIP_PC_CMOCKA)
      endif()
    endif()
  endif()
endif()
if(TARGET twip_cmocka)
  set(TWIP_CMOCKA_FOUND ON)
  set(TWIP_CMOCKA_WHY "")
endif()
