# tagvio_warnings(<target>): project warning flags, per target (never global).
function(tagvio_warnings target)
  target_compile_options(${target} PRIVATE -Wall -Wextra -Wpedantic -Wno-unused-parameter)
endfunction()
