"""bench/_host.py: the host line the benchmarks print at their head."""

import importlib.util
import os
from pathlib import Path

import llvmlite.binding as ll

SPEC = importlib.util.spec_from_file_location(
    "_host", Path(__file__).resolve().parents[1] / "bench" / "_host.py"
)
host = importlib.util.module_from_spec(SPEC)
SPEC.loader.exec_module(host)


def test_the_widest_vector_extension_of_a_feature_string():
    assert host.vector_isa("+sse2,+avx,+avx2,-avx512f,+fma") == "AVX2"
    assert host.vector_isa("+sse2,+avx2,+avx512f,+avx512dq") == "AVX-512"
    assert host.vector_isa("+sse2,-avx2") == "SSE"
    assert host.vector_isa("+neon,+fp-armv8") == ""
    assert host.vector_isa("") == ""


def test_the_line_names_the_target_the_isa_and_the_cores(monkeypatch):
    monkeypatch.delenv("NUMBA_CPU_NAME", raising=False)
    monkeypatch.delenv("NUMBA_CPU_FEATURES", raising=False)
    line = host.host_line()
    assert line.startswith("host: ")
    assert f"LLVM target {ll.get_host_cpu_name()}" in line
    assert f", {os.cpu_count() or 1} cores, " in line
    isa = host.vector_isa(ll.get_host_cpu_features().flatten())
    assert (f"({isa})" in line) == bool(isa)
    monkeypatch.setenv("NUMBA_CPU_NAME", "znver3")
    line = host.host_line()
    assert "LLVM target znver3" in line
    assert (f"(the host has {isa})" in line) == bool(isa)  # not the named CPU's own
    monkeypatch.setenv("NUMBA_CPU_FEATURES", "+sse2,+avx,+avx2,+fma")
    assert "LLVM target znver3 (AVX2), " in host.host_line()
