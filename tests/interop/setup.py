#!/usr/bin/env python3
"""Create (once) the Python virtual environments the interop suites compare against.

Usage: python3 tests/interop/setup.py ENV [ENV ...]   (ENV: a requirements-ENV.txt here)

Each environment lives in target/interop/venv-ENV and is rebuilt when its requirements file
changes (or its interpreter has gone). A file lock makes concurrent callers (parallel tests, CI)
wait instead of racing. Prints the path of each environment's python, one per line. These
environments are checks on s2act, never part of its runtime path.

A requirements file may name the interpreter its environment needs in a comment line before
its first requirement, e.g. `# python: 3.10` (lava-nc 0.10.0 requires >=3.10,<3.11). It is
looked up as $S2ACT_PYTHON_3_10 (an explicit path), then `python3.10` on PATH, then
~/.pyenv/versions/3.10.*/bin/python3.10 (newest patch first); a candidate counts only if it
runs, reports that version and has venv and ensurepip (a pyenv shim for a version that is not
selected fails to run and is skipped). Without such a line the environment uses the Python
that runs this script.

A `# pip: --no-deps` line there installs the file with `pip install --no-deps`: the file then
pins the complete set of packages itself, which lets it leave out a dependency that a package
declares but the suite never imports (e.g. lava-dl's torch).
"""
import fcntl
import glob
import hashlib
import os
import re
import shutil
import subprocess
import sys

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.abspath(os.path.join(HERE, "..", ".."))
BASE = os.path.join(os.environ.get("CARGO_TARGET_DIR", os.path.join(ROOT, "target")), "interop")

_PYTHON_LINE = re.compile(r"^#\s*python:\s*(\d+\.\d+)\s*$")
_PIP_LINE = re.compile(r"^#\s*pip:\s*(.*?)\s*$")
_PIP_OPTIONS = {"--no-deps"}
_PROBE = "import sys, venv, ensurepip; print('%d.%d' % sys.version_info[:2])"


def header(req: str):
    """(python `X.Y` or None, extra pip options) from the comment lines before the first
    requirement: `# python: X.Y` and `# pip: --no-deps`."""
    version, options = None, []
    with open(req) as f:
        for line in f:
            line = line.strip()
            if not line:
                continue
            if not line.startswith("#"):
                break
            m = _PYTHON_LINE.match(line)
            if m:
                version = m.group(1)
            m = _PIP_LINE.match(line)
            if m:
                for opt in m.group(1).split():
                    if opt not in _PIP_OPTIONS:
                        sys.exit(f"setup.py: {req}: unsupported `# pip:` option {opt} (allowed: {sorted(_PIP_OPTIONS)})")
                    options.append(opt)
    return version, options


def _patch_key(path: str):
    m = re.search(r"/versions/(\d+)\.(\d+)\.(\d+)", path)
    return tuple(int(x) for x in m.groups()) if m else (0, 0, 0)


def find_python(version: str) -> str:
    """An interpreter of version `X.Y` that can create a venv, or exit with the places tried."""
    candidates = []
    override = os.environ.get("S2ACT_PYTHON_" + version.replace(".", "_"))
    if override:
        candidates.append(override)
    on_path = shutil.which(f"python{version}")
    if on_path:
        candidates.append(on_path)
    pyenv_root = os.environ.get("PYENV_ROOT", os.path.expanduser("~/.pyenv"))
    pattern = os.path.join(pyenv_root, "versions", f"{version}.*", "bin", f"python{version}")
    candidates += sorted(glob.glob(pattern), key=_patch_key, reverse=True)
    candidates += [f"/usr/local/bin/python{version}", f"/usr/bin/python{version}"]
    tried = []
    for cand in dict.fromkeys(candidates):
        if not os.path.exists(cand):
            continue
        try:
            out = subprocess.run([cand, "-c", _PROBE], capture_output=True, text=True, timeout=60)
        except (OSError, subprocess.SubprocessError) as e:
            tried.append(f"{cand} ({e})")
            continue
        if out.returncode == 0 and out.stdout.strip() == version:
            return cand
        why = f"reports {out.stdout.strip()}" if out.returncode == 0 else (
            (out.stderr.strip().splitlines() or [f"exit {out.returncode}"])[0].strip()[:120])
        tried.append(f"{cand} ({why})")
    sys.exit(
        f"setup.py: no working Python {version} (needs venv and ensurepip); tried "
        + ("; ".join(tried) or f"$S2ACT_PYTHON_{version.replace('.', '_')}, python{version} on PATH, {pattern}")
        + f". Install one (e.g. `pyenv install {version}`) or point S2ACT_PYTHON_{version.replace('.', '_')} at it."
    )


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
        if os.path.exists(marker) and open(marker).read().strip() == digest and os.path.exists(python):
            return python
        version, pip_options = header(req)
        base_python = find_python(version) if version else sys.executable
        shutil.rmtree(venv, ignore_errors=True)
        subprocess.run([base_python, "-m", "venv", venv], check=True)
        pip = [python, "-m", "pip", "--disable-pip-version-check", "-q"]
        subprocess.run(pip + ["install", "-U", "pip", "wheel", "setuptools"], check=True)
        subprocess.run(pip + ["install", *pip_options, "-r", req], check=True)
        with open(marker, "w") as f:
            f.write(digest)
    return python


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    for name in sys.argv[1:]:
        print(ensure(name))
