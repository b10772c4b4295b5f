#!/bin/sh
# Runs a command as it would run on another x86-64 CPU: an AMD EPYC (Zen 2) without AVX-512,
# emulated by qemu-user, with a 32 KiB 8-way L1d shown in a private /sys (gemm sizes its
# depth blocks from the cache it reads there). So gemm takes its AVX2 kernels and their
# 512-deep blocks, and burn-flex its 8-lane SIMD, where the host may run AVX-512 and blocks of
# 1,024. Root only (a mount namespace); the host's /sys is untouched.
#
# usage: other_cpu.sh COMMAND [ARGS...]
set -eu
exec unshare --mount --propagation private sh -c '
  set -eu
  mount -t tmpfs psi-cpu /sys/devices/system/cpu
  # In a subshell: `set --` below would replace the command in "$@".
  (for c in 0 1; do
    for cache in "0 1 Data 32K 8" "2 2 Unified 512K 8"; do
      set -- $cache
      d=/sys/devices/system/cpu/cpu$c/cache/index$1
      mkdir -p "$d"
      echo "$2" > "$d/level"
      echo "$3" > "$d/type"
      echo "$4" > "$d/size"
      echo "$5" > "$d/ways_of_associativity"
      echo 64 > "$d/coherency_line_size"
      echo "$c" > "$d/shared_cpu_list"
    done
  done)
  shift
  # Less what qemu-user cannot emulate (it would warn of each); none of them is arithmetic.
  no=rdseed,-sha-ni,-rdpid,-fxsr-opt,-misalignsse,-3dnowprefetch,-osvw,-topoext,-perfctr-core
  no=$no,-clzero,-xsaveerptr,-wbnoinvd,-ibpb,-amd-stibp,-nrip-save,-xsavec,-xsaves
  exec qemu-x86_64 -cpu "EPYC-Rome,-$no" "$@"
' other_cpu.sh -- "$@"
