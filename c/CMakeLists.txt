# fieldcal-c: apply and fit calibrations on the device (C99, no heap, float32 interfaces).
cmake_minimum_required(VERSION 3.13)
project(fieldcal_c C)

set(CMAKE_C_STANDARD 99)
set(CMAKE_C_STANDARD_REQUIRED ON)
set(CMAKE_C_EXTENSIONS OFF)

option(FC_BUILD_TESTS "Build the cmocka unit tests (needs libcmocka-dev)" ON)
option(FC_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)

if(CMAKE_C_COMPILER_ID MATCHES "GNU|Clang")
  add_compile_options(-Wall -Wextra -Werror -pedantic -Wshadow -Wconversion -Wno-sign-conversion)
  if(FC_SANITIZE)
    add_compile_options(-fsanitize=address,undefined,float-cast-overflow -fno-sanitize-recover=all
                        -fno-omit-frame-pointer)
    add_link_options(-fsanitize=address,undefined,float-cast-overflow)
  endif()
endif()

add_library(fieldcal STATIC
  src/fc_cal.c
  src/fc_linalg.c
  src/fc_ellipsoid.c
  src/fc_accel.c
  src/fc_detect.c
  src/fc_coverage.c
  src/fc_refine.c
  src/fc_mag.c
)
target_include_directories(fieldcal PUBLIC ${CMAKE_CURRENT_SOURCE_DIR}/include
                                    PRIVATE ${CMAKE_CURRENT_SOURCE_DIR}/src)
# sqrt and fabs only (checked by tests/test_clib.py on the object files).
find_library(FC_LIBM m)
if(FC_LIBM)
  target_link_libraries(fieldcal PUBLIC ${FC_LIBM})
endif()

add_executable(fit_csv examples/fit_csv.c)
target_link_libraries(fit_csv PRIVATE fieldcal)
add_executable(firmware_host examples/firmware.c examples/firmware_host.c)
target_link_libraries(firmware_host PRIVATE fieldcal)

if(FC_BUILD_TESTS)
  find_path(CMOCKA_INCLUDE_DIR cmocka.h)
  find_library(CMOCKA_LIBRARY cmocka)
  if(NOT CMOCKA_INCLUDE_DIR OR NOT CMOCKA_LIBRARY)
    message(FATAL_ERROR "cmocka not found: install libcmocka-dev (Debian/Ubuntu) or configure with -DFC_BUILD_TESTS=OFF")
  endif()
  enable_testing()
  foreach(name test_apply test_fit test_detect test_coverage)
    add_executable(${name} tests/${name}.c)
    target_include_directories(${name} PRIVATE ${CMOCKA_INCLUDE_DIR} ${CMAKE_CURRENT_SOURCE_DIR}/tests)
    target_link_libraries(${name} PRIVATE fieldcal ${CMOCKA_LIBRARY})
    add_test(NAME ${name} COMMAND ${name})
  endforeach()
  add_test(NAME firmware_host COMMAND firmware_host)
  # The sample-stream fuzz target with its own driver (bench/clib.py --fuzz runs 10^6 inputs).
  add_executable(fuzz_stream tests/fuzz_stream.c)
  target_compile_definitions(fuzz_stream PRIVATE FC_FUZZ_MAIN)
  target_link_libraries(fuzz_stream PRIVATE fieldcal)
  add_test(NAME fuzz_stream COMMAND fuzz_stream 2000)
endif()
