# C unit tests of the firmware library (cmocka), registered with CTest.
# Built by firmware/CMakeLists.txt when TWIP_TESTS=ON:
#   cmake -S firmware -B build && cmake --build build && ctest --test-dir build --output-on-failure
set(TWIP_C_TESTS params modes uwb attitude trajectory supervisor traction recovery reference motor curloop control tick)
if(TWIP_LINK_ENABLED)
  list(APPEND TWIP_C_TESTS link)    # the MAVLink parser, framing, commands, failsafe
else()
  list(APPEND TWIP_C_TESTS nolink)  # what a TWIP_LINK=OFF library does instead
endif()
foreach(t IN LISTS TWIP_C_TESTS)
  add_executable(twip_test_${t} ${CMAKE_CURRENT_SOURCE_DIR}/test_${t}.c)
  target_link_libraries(twip_test_${t} PRIVATE twip twip_cmocka m)
  set_target_properties(twip_test_${t} PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON C_EXTENSIONS OFF)
  target_compile_options(twip_test_${t} PRIVATE -Wall -Wextra -Wshadow -Wconversion -Werror)
  add_test(NAME c_${t} COMMAND twip_test_${t})
endforeach()
if(TWIP_LINK_ENABLED)
  # the test packs its frames with the generated MAVLink headers
  add_dependencies(twip_test_link twip_mavlink_headers)
  target_include_directories(twip_test_link SYSTEM PRIVATE ${TWIP_MAV_GEN_DIR})
endif()

# The installed package from a consumer's side: install this build into a
# scratch prefix, then configure, build and run examples/c_consumer against it
# with find_package(twip) (tests/c/consumer_check.cmake).
add_test(NAME c_consumer_find_package
  COMMAND ${CMAKE_COMMAND}
          -DBUILD_DIR=${PROJECT_BINARY_DIR}
          -DWORK_DIR=${CMAKE_CURRENT_BINARY_DIR}/consumer
          -DCONSUMER_SRC=${CMAKE_CURRENT_SOURCE_DIR}/../../examples/c_consumer
          -DGENERATOR=${CMAKE_GENERATOR}
          -DC_COMPILER=${CMAKE_C_COMPILER}
          -P ${CMAKE_CURRENT_SOURCE_DIR}/consumer_check.cmake)
