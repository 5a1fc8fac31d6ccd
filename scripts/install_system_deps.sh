#!/usr/bin/env bash
# Installs the Debian packages the firmware build, QEMU tests and fuzzing need, only when missing.
set -euo pipefail
need=()
command -v arm-none-eabi-gcc >/dev/null 2>&1 || need+=(gcc-arm-none-eabi)
[ -e /usr/lib/arm-none-eabi/newlib ] || [ -e /usr/lib/arm-none-eabi/lib ] || need+=(libnewlib-arm-none-eabi)
command -v qemu-system-arm >/dev/null 2>&1 || need+=(qemu-system-arm)
# the host compiler and C headers: host-port firmware, board-header compile test
command -v gcc >/dev/null 2>&1 || need+=(gcc)
[ -e /usr/include/stdio.h ] || need+=(libc6-dev)
command -v clang >/dev/null 2>&1 || need+=(clang)
# Python's C headers, for the compiled kernels (neuroflow_hil/native); a Debian Python keeps
# them in libpythonX.Y-dev
py_include="$("${PYTHON:-python3}" -c 'import sysconfig; print(sysconfig.get_paths()["include"])' 2>/dev/null || true)"
if [ -n "$py_include" ] && [ ! -e "$py_include/Python.h" ]; then
    case "$py_include" in /usr/include/python3*) need+=("lib$(basename "$py_include")-dev") ;; esac
fi
# a headless browser and its driver for the live view's page tests
command -v chromium >/dev/null 2>&1 || need+=(chromium)
command -v chromedriver >/dev/null 2>&1 || need+=(chromium-driver)
# pdftoppm, to rasterise the report's PDF in its tests
command -v pdftoppm >/dev/null 2>&1 || need+=(poppler-utils)
# libFuzzer's runtime is only a Recommends of clang: check that a fuzz target links.
fuzz_probe="$(mktemp -d)"
echo 'int LLVMFuzzerTestOneInput(const unsigned char *d, unsigned long n) { (void)d; (void)n; return 0; }' \
    > "$fuzz_probe/probe.c"
clang -fsanitize=fuzzer "$fuzz_probe/probe.c" -o "$fuzz_probe/probe" >/dev/null 2>&1 || need+=(libclang-rt-dev)
rm -rf "$fuzz_probe"
if [ ${#need[@]} -eq 0 ]; then exit 0; fi
echo "installing Debian packages: ${need[*]}"
SUDO=""
[ "$(id -u)" -eq 0 ] || SUDO="sudo"
export DEBIAN_FRONTEND=noninteractive
$SUDO apt-get update -qq
$SUDO apt-get install -y -qq --no-install-recommends "${need[@]}"
