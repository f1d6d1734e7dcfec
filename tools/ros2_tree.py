"""A real ROS 2 for the tests and benchmarks: find or extract it, build this package against it.

    python tools/ros2_tree.py [--distro humble] [--env]

Order of choice: a ROS 2 already sourced in the calling environment (``ROS_DISTRO`` set and
``rclpy`` under ``AMENT_PREFIX_PATH``) whose distribution is the one asked for; else the
relocatable tarball ``ros2-<distro>-minimal.tar.xz`` from ``TUBE_MODAL_ROS2_DIR`` (default
``../shared/ros2`` beside the checkout; Jazzy in its ``jazzy/`` folder), extracted once into
``.ros2/<distro>-<sha256 of the tarball, 16 digits>/`` of the checkout, so that a rebuilt
tarball gets an extraction of its own (older extractions of that distribution are removed).
This package's interfaces are then built with its own ``CMakeLists.txt`` into ``install/``
beside the extraction (plain CMake, as the tree's README says); a sourced tree builds into
``.ros2/<distro>-sourced-<hash of its prefix>/``.

:func:`ros2_environment` returns the environment in which ``ros2``, ``ros2 run`` and rclpy
work: the tree's ``setup.bash`` applied to a clean environment, the install prefix added,
the current interpreter's ``bin`` first on ``PATH`` (so that ``ros2 run`` starts the nodes
with the Python that has numpy, scipy and the rest) and this checkout first on
``PYTHONPATH``.
"""

from __future__ import annotations

import argparse
import contextlib
import fcntl
import hashlib
import json
import os
import shutil
import subprocess
import sys
import tarfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
CACHE = ROOT / ".ros2"
CLEAN_PATH = "/usr/sbin:/usr/bin:/sbin:/bin"
PYTHON_DIR = "lib/python3.11/site-packages"


class Ros2UnavailableError(RuntimeError):
    """No ROS 2 of the asked distribution can be found or built here."""


@dataclass(frozen=True)
class Ros2Tree:
    """A usable ROS 2 with this package built against it."""

    distro: str
    prefix: Path
    install: Path
    env: dict[str, str]

    def run(self, command: list[str], **kwargs: object) -> subprocess.CompletedProcess[str]:
        """Run ``command`` in the tree's environment (text output captured)."""
        options: dict[str, object] = {
            "capture_output": True,
            "text": True,
            "timeout": 60,
            "check": False,
        }
        options.update(kwargs)
        env = {**self.env, **dict(options.pop("env", {}) or {})}  # type: ignore[call-overload]
        return subprocess.run(command, env=env, **options)  # type: ignore[call-overload]  # noqa: PLW1510


def tarball_dir() -> Path:
    """Folder of the ROS 2 tarballs: ``TUBE_MODAL_ROS2_DIR``, else ``../shared/ros2`` beside
    the checkout, else ``/work/shared/ros2``."""
    if os.environ.get("TUBE_MODAL_ROS2_DIR"):
        return Path(os.environ["TUBE_MODAL_ROS2_DIR"])
    for candidate in (ROOT.parent / "shared" / "ros2", Path("/work/shared/ros2")):
        if candidate.is_dir():
            return candidate
    return ROOT.parent / "shared" / "ros2"


def tarball(distro: str) -> Path:
    """Path of the minimal tarball of ``distro`` (may not exist)."""
    base = tarball_dir()
    name = f"ros2-{distro}-minimal.tar.xz"
    return base / name if distro == "humble" else base / distro / name


def _sourced_prefix(distro: str) -> Path | None:
    if os.environ.get("ROS_DISTRO", "") != distro:
        return None
    for entry in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if entry and (Path(entry) / "share" / "rclpy").is_dir():
            for script in ("setup.bash", "local_setup.bash"):
                if (Path(entry) / script).is_file():
                    return Path(entry)
    return None


def _digest(path: Path) -> str:
    sha = hashlib.sha256()
    with path.open("rb") as stream:
        for chunk in iter(lambda: stream.read(1 << 20), b""):
            sha.update(chunk)
    return sha.hexdigest()[:16]


def cache_dir(distro: str, prefix: Path | None = None) -> Path:
    """Cache folder of ``distro``: keyed by the tarball's checksum, or by a sourced ``prefix``."""
    if prefix is not None:
        key = hashlib.sha256(str(prefix).encode()).hexdigest()[:16]
        return CACHE / f"{distro}-sourced-{key}"
    source = tarball(distro)
    if not source.is_file():
        message = f"no ROS 2 {distro}: none sourced and no tarball at {source}"
        raise Ros2UnavailableError(message)
    return CACHE / f"{distro}-{_digest(source)}"


def _remove_stale(distro: str, keep: Path) -> None:
    """Extractions and builds of ``distro`` from other tarballs (or the unkeyed layout)."""
    if not CACHE.is_dir():
        return
    stale = [f"ros2-{distro}", f"build-{distro}", f"install-{distro}", f"build-{distro}.log"]
    for entry in CACHE.iterdir():
        name = entry.name
        keyed = name.startswith(f"{distro}-") and "-sourced-" not in name
        if entry != keep and (name in stale or keyed):
            if entry.is_dir():
                shutil.rmtree(entry, ignore_errors=True)
            else:
                entry.unlink(missing_ok=True)


@contextlib.contextmanager
def _locked(distro: str) -> Iterator[None]:
    """Hold the exclusive lock of ``distro``'s cache (``.ros2/<distro>.lock``)."""
    CACHE.mkdir(parents=True, exist_ok=True)
    with (CACHE / f"{distro}.lock").open("w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(lock, fcntl.LOCK_UN)


def _extracted_prefix(distro: str, cache: Path) -> Path:
    prefix = cache / f"ros2-{distro}"
    if (prefix / "setup.bash").is_file():
        return prefix
    _remove_stale(distro, cache)
    cache.mkdir(parents=True, exist_ok=True)
    partial = cache / f".extract-{os.getpid()}"
    shutil.rmtree(partial, ignore_errors=True)
    partial.mkdir()
    with tarfile.open(tarball(distro)) as archive:
        archive.extractall(partial, filter="tar")
    (partial / f"ros2-{distro}").rename(prefix)
    shutil.rmtree(partial, ignore_errors=True)
    return prefix


def _sourced_env(prefix: Path) -> dict[str, str]:
    script = "setup.bash" if (prefix / "setup.bash").is_file() else "local_setup.bash"
    base = {
        "PATH": CLEAN_PATH,
        "HOME": os.environ.get("HOME", "/root"),
        "LANG": os.environ.get("LANG", "C.UTF-8"),
    }
    done = subprocess.run(
        ["bash", "-c", f'set +u; source "{prefix / script}" >/dev/null 2>&1; env -0'],
        env=base,
        capture_output=True,
        check=True,
    )
    env = dict(item.split("=", 1) for item in done.stdout.decode().split("\0") if "=" in item)
    if "ROS_DISTRO" not in env:
        message = f"sourcing {prefix / script} did not set ROS_DISTRO"
        raise Ros2UnavailableError(message)
    return env


def _prepend(env: dict[str, str], key: str, *entries: str) -> None:
    old = [e for e in env.get(key, "").split(os.pathsep) if e]
    env[key] = os.pathsep.join([*entries, *[e for e in old if e not in entries]])


def _build(distro: str, env: dict[str, str], cache: Path) -> Path:
    build = cache / "build"
    install = cache / "install"
    log = cache / "build.log"
    cache.mkdir(parents=True, exist_ok=True)
    steps = [
        [
            "cmake",
            "-S",
            str(ROOT),
            "-B",
            str(build),
            f"-DCMAKE_INSTALL_PREFIX={install}",
            "-DBUILD_TESTING=OFF",
            f"-DPYTHON_INSTALL_DIR={PYTHON_DIR}",
            "-DPython3_EXECUTABLE=/usr/bin/python3",
        ],
        ["make", "-j2", "-C", str(build), "install"],
    ]
    with log.open("w") as out:
        for step in steps:
            done = subprocess.run(step, env=env, stdout=out, stderr=subprocess.STDOUT, check=False)
            if done.returncode:
                message = f"building against ROS 2 {distro} failed: {' '.join(step)} (see {log})"
                raise Ros2UnavailableError(message)
    return install


def ros2_tree(distro: str = "humble", *, build: bool = True) -> Ros2Tree:
    """Find or extract ROS 2 ``distro`` and build this package against it.

    Raises
    ------
    Ros2UnavailableError
        Neither a sourced tree nor a tarball, or the build failed (the message says which).
    """
    if shutil.which("cmake") is None:
        message = "cmake is not installed (apt-get install cmake g++ python3-dev)"
        raise Ros2UnavailableError(message)
    sourced = _sourced_prefix(distro)
    cache = cache_dir(distro, sourced)
    with _locked(distro):  # test workers (pytest -n) extract and build one at a time
        prefix = sourced or _extracted_prefix(distro, cache)
        env = _sourced_env(prefix)
        install = cache / "install"
        if build:
            install = _build(distro, env, cache)
    site = str(install / PYTHON_DIR)
    _prepend(env, "AMENT_PREFIX_PATH", str(install))
    _prepend(env, "CMAKE_PREFIX_PATH", str(install))
    _prepend(env, "LD_LIBRARY_PATH", str(install / "lib"))
    _prepend(env, "PYTHONPATH", str(ROOT), site)
    _prepend(env, "PATH", str(Path(sys.executable).parent))
    env["RMW_IMPLEMENTATION"] = "rmw_cyclonedds_cpp"
    env["PYTHONUNBUFFERED"] = "1"
    env["PYTHONDONTWRITEBYTECODE"] = "1"
    env["TUBE_MODAL_RUNTIME"] = "rclpy"
    for key in ("VIRTUAL_ENV", "PYTHONHOME", "CYCLONEDDS_URI", "ROS_LOCALHOST_ONLY"):
        env.pop(key, None)
    return Ros2Tree(distro, prefix, install, env)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n", 1)[0])
    parser.add_argument("--distro", default="humble")
    parser.add_argument("--env", action="store_true", help="print the environment as JSON")
    args = parser.parse_args()
    try:
        tree = ros2_tree(args.distro)
    except Ros2UnavailableError as exc:
        print(exc, file=sys.stderr)
        return 1
    if args.env:
        print(json.dumps(tree.env, indent=1, sort_keys=True))
    else:
        print(f"ROS 2 {tree.distro} at {tree.prefix}; package installed in {tree.install}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
