# A minimal project that uses an installed twip library:
#   cmake --install build --prefix P
#   cmake -S examples/c_consumer -B build-app -DCMAKE_PREFIX_PATH=P && cmake --build build-app
#   build-app/twip_consumer        # prints nothing, exits 0 on success
cmake_minimum_required(VERSION 3.16)
project(twip_consumer C)
find_package(twip 0.1 CONFIG REQUIRED)
add_executable(twip_consumer main.c)
target_link_libraries(twip_consumer PRIVATE twip::twip)
set_target_properties(twip_consumer PROPERTIES C_STANDARD 11 C_STANDARD_REQUIRED ON)
