"""A real ``piezolab serve`` for the tests: a free loopback port, a fresh data
directory, the URL read from its log (as scripts/client-check.sh does)."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import time
from pathlib import Path
from typing import Optional

REPO = Path(__file__).resolve().parents[3]


def binary() -> Path:
    """``$PIEZOLAB_BIN``, else the workspace's debug build, else ``piezolab`` on PATH."""
    if os.environ.get("PIEZOLAB_BIN"):
        return Path(os.environ["PIEZOLAB_BIN"])
    debug = REPO / "target" / "debug" / "piezolab"
    if debug.exists():
        return debug
    found = shutil.which("piezolab")
    if found is None:
        raise RuntimeError("no piezolab binary: build it or set PIEZOLAB_BIN")
    return Path(found)


def piezolab(*args: str) -> str:
    """Runs a ``piezolab`` command to its end; its standard output."""
    done = subprocess.run([str(binary()), *args], capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        raise RuntimeError(f"piezolab {' '.join(args)}: {done.stderr}")
    return done.stdout


class Server:
    """A running server on its own data directory; :meth:`stop` ends it."""

    def __init__(self, data: Path, *extra: str) -> None:
        self.data = data
        self.log = data / "serve.log"
        with open(self.log, "wb") as log:
            self.proc = subprocess.Popen(
                [str(binary()), "serve", "--addr", "127.0.0.1:0", "--data", str(data), *extra],
                stdout=log, stderr=subprocess.STDOUT, cwd=REPO)
        self.url = self._wait_for_url()

    def _wait_for_url(self, timeout_s: float = 20.0) -> str:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            m = re.search(r"http://[0-9.:]+", self.log.read_text())
            if m:
                return m.group(0)
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        self.stop()
        raise RuntimeError(f"the server did not start:\n{self.log.read_text()}")

    def stop(self) -> Optional[int]:
        """Ends the server (SIGTERM: running loops ramp down first); its exit code."""
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(timeout=40)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode
