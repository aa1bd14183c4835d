"""A cached kernel whose callee in another file changed is compiled again, not loaded stale."""

import subprocess
import sys
import textwrap

from varigain import _numba_stamps

RUN = textwrap.dedent("""
    import sys
    from pathlib import Path
    sys.path.insert(0, sys.argv[1])
    from varigain import _numba_setup, _numba_stamps
    {roots}
    _numba_setup.install()
    import caller
    print(caller.g(1.0))
""")


def _g_in_a_new_process(tmp_path, ours: bool) -> str:
    roots = "_numba_stamps.ROOTS.append(Path(sys.argv[1]).resolve())" if ours else ""
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "numba"), "PATH": "/usr/bin:/bin"}
    out = subprocess.run([sys.executable, "-c", RUN.format(roots=roots), str(tmp_path / "pkg")],
                         capture_output=True, text=True, env=env, check=True)  # fmt: skip
    return out.stdout.strip()


def _modules(tmp_path, offset: str) -> None:
    pkg = tmp_path / "pkg"
    pkg.mkdir(parents=True, exist_ok=True)
    (pkg / "callee.py").write_text(
        f"from numba import njit\n\n\n@njit(cache=True)\ndef f(x):\n    return x + {offset}\n"
    )
    caller = pkg / "caller.py"
    if not caller.exists():  # written once: its own stamp stays, whatever numba stamps with
        caller.write_text(
            "from numba import njit\n\nfrom callee import f\n\n\n"
            "@njit(cache=True)\ndef g(x):\n    return 2.0 * f(x)\n"
        )


def test_a_kernel_of_the_package_sees_its_callees_edit(tmp_path):
    """numba alone keeps g's cached code after f changes (the control: 4.0 stays); with the
    package's digest in the stamp, g is compiled again (202.0)."""
    _modules(tmp_path / "plain", "1.0")
    assert _g_in_a_new_process(tmp_path / "plain", ours=False) == "4.0"
    _modules(tmp_path / "plain", "100.0")
    assert _g_in_a_new_process(tmp_path / "plain", ours=False) == "4.0"  # numba's stale copy
    _modules(tmp_path / "ours", "1.0")
    assert _g_in_a_new_process(tmp_path / "ours", ours=True) == "4.0"
    _modules(tmp_path / "ours", "100.0")
    assert _g_in_a_new_process(tmp_path / "ours", ours=True) == "202.0"


def test_the_digest_covers_every_source_file_and_only_those(tmp_path):
    (tmp_path / "a.py").write_text("A = 1\n")
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "b.py").write_text("B = 1\n")
    first = _numba_stamps.package_digest(tmp_path)
    assert _numba_stamps.package_digest(tmp_path) == first  # once per process
    _numba_stamps._DIGESTS.clear()
    (tmp_path / "notes.txt").write_text("not a source\n")
    assert _numba_stamps.package_digest(tmp_path) == first
    _numba_stamps._DIGESTS.clear()
    (tmp_path / "sub" / "b.py").write_text("B = 2\n")
    assert _numba_stamps.package_digest(tmp_path) != first
    _numba_stamps._DIGESTS.clear()
