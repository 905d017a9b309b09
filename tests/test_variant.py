"""The libLLVM check gives one actionable line (the fix command) when the library is missing or too old."""
from simsensors.render import variant


def test_llvm_status_reports_missing_and_old(monkeypatch):
    monkeypatch.delenv("DRJIT_LIBLLVM_PATH", raising=False)
    monkeypatch.setattr(variant, "find_libllvm", lambda: (None, None))
    ok, msg = variant.llvm_status()
    assert not ok and "apt-get install -y libllvm19" in msg and "\n" not in msg
    monkeypatch.setattr(variant, "find_libllvm", lambda: ("/usr/lib/x86_64-linux-gnu/libLLVM-15.so.1", 15))
    ok, msg = variant.llvm_status()
    assert not ok and "libLLVM 15 is too old" in msg and "libllvm19" in msg
    monkeypatch.setattr(variant, "find_libllvm", lambda: ("/usr/lib/x86_64-linux-gnu/libLLVM-19.so.1", 19))
    assert variant.llvm_status() == (True, "/usr/lib/x86_64-linux-gnu/libLLVM-19.so.1")


def test_this_machine_has_a_usable_llvm():
    """CI installs libllvm19 (setup.sh); the renderer then runs the LLVM variant."""
    from simsensors.render import mitsuba_backend  # noqa: F401
    mi = variant.activate()
    assert mi.variant() == "llvm_ad_rgb"
