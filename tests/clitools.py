"""Running the project's commands as a user does, for the hardening and fuzzing tests."""

from __future__ import annotations

import contextlib
import io
import os
import runpy
import subprocess
import sys
import warnings
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def command(*argv: str, cwd: Path, module: str | None = None, script: str | None = None, outside: bool = False):
    """``python -m module argv`` (or ``python script argv``) from ``cwd``, as a user would type it: a
    subprocess when ``outside``, else the same ``__main__`` run in this process (seconds faster)."""
    if outside:
        env = dict(os.environ, PYTHONPATH=str(ROOT), NUMBA_NUM_THREADS="1")
        head = ["-m", module] if module else [str(ROOT / script)]
        return subprocess.run([sys.executable, *head, *argv], cwd=cwd, env=env, capture_output=True, text=True,
                              timeout=300)
    out, err, code, here = io.StringIO(), io.StringIO(), 0, os.getcwd()
    saved_argv = sys.argv
    try:
        os.chdir(cwd)
        sys.argv = [module or script, *argv]
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err), warnings.catch_warnings():
            # runpy re-running a module that its package imported already
            warnings.filterwarnings("ignore", "'.*' found in sys.modules", RuntimeWarning)
            try:
                runpy.run_module(module, run_name="__main__") if module else runpy.run_path(str(ROOT / script),
                                                                                             run_name="__main__")
            except SystemExit as exc:
                code = exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    finally:
        os.chdir(here)
        sys.argv = saved_argv
    return subprocess.CompletedProcess(argv, code, out.getvalue(), err.getvalue())


def one_line_error(done, code: int = 2, needle: str = "") -> str:
    err = done.stderr
    assert done.returncode == code, (done.returncode, err)
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    assert needle in err, err
    return err
