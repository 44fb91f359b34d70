"""Finding a libLLVM that Dr.Jit can use, and saying what to install when there is none."""

import pytest

from render_backend import mitsuba_setup
from render_backend.mitsuba_setup import RenderSetupError, ensure_llvm, llvm_candidates, probe_llvm


def test_candidates_are_ordered_newest_first():
    versions = [mitsuba_setup._version(path) for path in llvm_candidates()]
    assert versions == sorted(versions, reverse=True)
    assert mitsuba_setup._version("/usr/lib/x86_64-linux-gnu/libLLVM.so.19.1") == (19, 1)
    assert mitsuba_setup._version("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1") == (15,)


def test_a_working_libllvm_is_found_and_its_probe_cached(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    chosen = ensure_llvm()
    assert probe_llvm(chosen) is None
    assert (tmp_path / "swatchlab" / "libllvm-probe.json").is_file()


def test_a_bad_library_is_named_with_what_to_install(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    fake = tmp_path / "libLLVM-99.so"
    fake.write_bytes(b"not a shared library")
    assert probe_llvm(str(fake)) is not None  # Dr.Jit cannot run a kernel with it
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(fake))
    with pytest.raises(RenderSetupError, match=r"does not work with Dr\.Jit.*apt-get install libllvm19"):
        ensure_llvm()
    monkeypatch.setenv("DRJIT_LIBLLVM_PATH", str(tmp_path / "missing.so"))
    with pytest.raises(RenderSetupError, match="no such file"):
        ensure_llvm()
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH")
    monkeypatch.setattr(mitsuba_setup, "llvm_candidates", lambda: [str(fake)])
    with pytest.raises(RenderSetupError, match=r"no libLLVM that Dr\.Jit's LLVM backend can use"):
        ensure_llvm()
