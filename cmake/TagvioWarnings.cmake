# tagvio_warnings(<target>): project warning flags, per target (never global).
#
# With the native instruction set (cmake/TagvioArch.cmake), GCC 12 reports Eigen's and its own wide-vector code
# through middle-end warnings that are false positives there: `__Y` "is (may be) used uninitialized" inside
# GCC's avx512fintrin.h (GCC bug 105593, fixed in GCC 13), and "array subscript partly outside array bounds" /
# "writing 64 bytes into a region of size 16" where the vectoriser merges adjacent small Eigen members into one
# AVX/AVX-512 load or store. They are switched off only for that combination; a TAGVIO_NATIVE_ARCH=OFF build keeps
# them.
function(tagvio_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wno-unused-parameter)
  if(TAGVIO_ARCH_FLAGS AND CMAKE_CXX_COMPILER_ID STREQUAL "GNU" AND CMAKE_CXX_COMPILER_VERSION VERSION_LESS 13)
    target_compile_options(${target} PRIVATE -Wno-maybe-uninitialized -Wno-uninitialized -Wno-array-bounds -Wno-stringop-overflow)
  endif()
endfunction()
