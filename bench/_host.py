"""The machine a benchmark ran on, as one line printed at the head of its output.

The ratios of ``bench_dem.py`` and ``bench_ca.py`` move with the host (docs/benchmarks.md): the
same code measured 9.0-9.7x LAMMPS on the settle on an AVX-512 host (Zen 5) and 6.8-7.0x on an
AVX2 one (Zen 3). The line names the CPU as the kernel reports it, the CPU that LLVM compiles
the kernels for (Numba's target: ``NUMBA_CPU_NAME`` and ``NUMBA_CPU_FEATURES`` where set, else
the host) and that target's widest vector extension, and the cores, so that a figure can be
read beside the host that gave it.
"""

from __future__ import annotations

import os
import platform


def cpu_model() -> str:
    """The CPU's model name from /proc/cpuinfo ('' where there is none: not Linux)."""
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return ""


def vector_isa(features: str) -> str:
    """The widest x86 vector extension in an LLVM feature string ('+avx512f,...'): 'AVX-512',
    'AVX2', 'SSE' or '' (none of them, as on ARM)."""
    on = {f[1:] for f in features.split(",") if f.startswith("+")}
    for name, flag in (("AVX-512", "avx512f"), ("AVX2", "avx2"), ("SSE", "sse2")):
        if flag in on:
            return name
    return ""


def host_line() -> str:
    """'host: <model>, LLVM target <cpu> (<ISA>), <n> cores, <machine>'; with ``NUMBA_CPU_NAME``
    set and no ``NUMBA_CPU_FEATURES``, '(the host has <ISA>)' instead."""
    import llvmlite.binding as ll

    named = os.environ.get("NUMBA_CPU_NAME")
    features = os.environ.get("NUMBA_CPU_FEATURES")
    target = named or ll.get_host_cpu_name()
    host_isa = vector_isa(ll.get_host_cpu_features().flatten())
    if features is not None:
        isa = vector_isa(features)
    elif named:  # the named CPU's own extensions: LLVM's, which the line does not look up
        isa = f"the host has {host_isa}" if host_isa else ""
    else:
        isa = host_isa
    isa_text = f" ({isa})" if isa else ""
    model = cpu_model() or platform.processor() or "unknown CPU"
    return (
        f"host: {model}, LLVM target {target}{isa_text}, {os.cpu_count() or 1} cores, "
        f"{platform.machine()}"
    )


if __name__ == "__main__":
    print(host_line())
