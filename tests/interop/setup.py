#!/usr/bin/env python3
"""Create (once) the Python virtual environments the interop suites compare against.

Usage: python3 tests/interop/setup.py ENV [ENV ...]   (ENV: a requirements-ENV.txt here)

Each environment lives in target/interop/venv-ENV and is rebuilt when its requirements file
changes. A file lock makes concurrent callers (parallel tests, CI) wait instead of racing.
Prints the path of each environment's python, one per line. These environments are checks on
s2act, never part of its runtime path.
"""
import fcntl
import hashlib
import os
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
BASE = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "interop")


def ensure(env: str) -> str:
    req = os.path.join(HERE, f"requirements-{env}.txt")
    if not os.path.exists(req):
        sys.exit(f"setup.py: no requirements file {req}")
    with open(req, "rb") as f:
        digest = hashlib.sha256(f.read()).hexdigest()
    venv = os.path.join(BASE, f"venv-{env}")
    python = os.path.join(venv, "bin", "python")
    marker = os.path.join(venv, ".s2act-requirements-sha256")
    os.makedirs(BASE, exist_ok=True)
    with open(os.path.join(BASE, f"venv-{env}.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if os.path.exists(marker) and open(marker).read().strip() == digest:
            return python
        shutil.rmtree(venv, ignore_errors=True)
        subprocess.run([sys.executable, "-m", "venv", venv], check=True)
        pip = [python, "-m", "pip", "--disable-pip-version-check", "-q"]
        subprocess.run(pip + ["install", "-U", "pip", "wheel", "setuptools"], check=True)
        subprocess.run(pip + ["install", "-r", req], check=True)
        with open(marker, "w") as f:
            f.write(digest)
    return python


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for name in sys.argv[1:]:
        print(ensure(name))
