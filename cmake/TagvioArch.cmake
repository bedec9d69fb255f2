# TAGVIO_ARCH_FLAGS: the instruction set tagvio is compiled for.
#
# With TAGVIO_NATIVE_ARCH (the default) every target is compiled with -march=native: Eigen then uses the CPU's
# widest vectors (AVX2/FMA, AVX-512 where present) for the filter's covariance updates, which dominate its cost
# (docs/performance.md: 2.4x faster at 100 tags in the state on an AVX-512 machine). The binaries then run only on
# CPUs with the build machine's instruction set; turn the option off to build for any x86-64, and to run valgrind
# (it does not execute AVX-512 instructions).
#
# The flags are PUBLIC on tagvio_core, so every target and every installed consumer compiles Eigen with the same
# vector width: Eigen's fixed-size types are aligned to it, and mixing widths across a library boundary breaks them.
set(TAGVIO_ARCH_FLAGS "")
if(TAGVIO_NATIVE_ARCH)
  include(CheckCXXCompilerFlag)
  check_cxx_compiler_flag(-march=native TAGVIO_HAS_MARCH_NATIVE)
  if(TAGVIO_HAS_MARCH_NATIVE)
    set(TAGVIO_ARCH_FLAGS -march=native)
  else()
    message(STATUS "tagvio: the compiler does not take -march=native; building for the default instruction set")
  endif()
endif()
