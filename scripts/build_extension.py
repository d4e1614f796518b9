"""Build the Blender extension: one installable zip per platform, validated by Blender's own tool.

    python scripts/build_extension.py [--platform linux-x64 ...] [--out build]

Stages addon/liptrack_blender with the default rig's files, the liptrack wheel (built from
this checkout) and the wheels of each platform that the core needs and Blender lacks (OpenCV,
numba and its llvmlite, at the versions installed here; downloaded from PyPI once, kept in
build/wheels-cache; numpy is not bundled: Blender ships it), writes the manifest's
``platforms`` and ``wheels``, then runs the extension tool that ships inside the bpy wheel
(``blender_ext.py build --split-platforms`` and ``validate``). Prints the zips.
"""

from __future__ import annotations

import argparse
import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

OPENCV = "opencv-python-headless==4.11.0.86"
#: Blender platform -> pip platform tag of the OpenCV wheel (abi3: any CPython 3).
PLATFORMS = {
    "linux-x64": "manylinux2014_x86_64",
    "windows-x64": "win_amd64",
    "macos-arm64": "macosx_13_0_arm64",
    "macos-x64": "macosx_13_0_x86_64",
}


class BuildError(Exception):
    pass


def extension_tool() -> Path:
    import importlib.util

    spec = importlib.util.find_spec("bpy")
    if spec is None or spec.origin is None:
        raise BuildError("the bpy module is needed for Blender's extension tool (pip install '.[test]')")
    found = sorted(Path(spec.origin).parent.glob("*/scripts/addons_core/bl_pkg/cli/blender_ext.py"))
    if not found:
        raise BuildError(f"no blender_ext.py inside {Path(spec.origin).parent}")
    return found[-1]


def _pip(*args: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "pip", *args], capture_output=True, text=True)
    if proc.returncode:
        raise BuildError(f"pip {' '.join(args[:2])} failed: {proc.stderr[-800:]}")


#: What the OpenCV wheel's file name contains for each platform.
WHEEL_NAME = {
    "linux-x64": ("manylinux", "x86_64"),
    "windows-x64": ("win_amd64",),
    "macos-arm64": ("macosx", "arm64"),
    "macos-x64": ("macosx", "x86_64"),
}


def bundled() -> list[tuple[str, str]]:
    """(requirement, wheel file prefix) of the wheels bundled beside liptrack's: OpenCV at its
    pin, numba and llvmlite at the versions installed here (pyproject.toml pins numba)."""
    from importlib.metadata import version

    return [
        (OPENCV, "opencv_python_headless-"),
        (f"numba=={version('numba')}", f"numba-{version('numba')}-"),
        (f"llvmlite=={version('llvmlite')}", f"llvmlite-{version('llvmlite')}-"),
    ]


def platform_wheel(requirement: str, prefix: str, platform: str, cache: Path) -> Path:
    """The wheel of ``requirement`` for ``platform`` (Blender's Python: CPython 3.11)."""

    def found():
        return [p for p in cache.glob(prefix + "*.whl") if all(w in p.name for w in WHEEL_NAME[platform])]

    if not found():
        tag = PLATFORMS[platform]
        _pip(
            "download", "-q", requirement, "--no-deps", "--only-binary=:all:", "--platform", tag,
            "--python-version", "3.11", "--implementation", "cp", "-d", str(cache),
        )  # fmt: skip
    if not found():
        raise BuildError(f"no {requirement} wheel for {platform} on PyPI")
    return found()[0]


def checkout_wheel(folder: Path) -> Path:
    """liptrack's wheel, built into ``folder`` from a copy of what it is made of: an in-tree
    build reuses build/lib, where modules moved or deleted since would still be packed."""
    import tempfile

    with tempfile.TemporaryDirectory(prefix="liptrack-wheel-") as tmp:
        source = Path(tmp)
        for name in ("pyproject.toml", "README.md"):
            shutil.copy2(ROOT / name, source / name)
        # (The built loops, _loops*, are this machine's: kernels.py.)
        ignore = shutil.ignore_patterns("__pycache__", "*.pyc", "*.nbi", "*.nbc", "_loops*")
        for name in ("liptrack", "rigs"):
            shutil.copytree(ROOT / name, source / name, ignore=ignore)
        _pip("wheel", "-q", "--no-deps", "-w", str(folder), str(source))
    return next(folder.glob("liptrack-*.whl"))


def stage(out: Path, platforms: list[str]) -> Path:
    staging = out / "extension" / "liptrack"
    if staging.exists():
        shutil.rmtree(staging)
    shutil.copytree(
        ROOT / "addon" / "liptrack_blender", staging, ignore=shutil.ignore_patterns("__pycache__")
    )
    rigs = staging / "rigs"
    rigs.mkdir()
    for name in ("default_head.usdc", "default_head.rig.json", "default_head.map.json", "arkit.map.json"):
        shutil.copy2(ROOT / "rigs" / name, rigs / name)
    wheels = staging / "wheels"
    wheels.mkdir()
    checkout_wheel(wheels)
    cache = out / "wheels-cache"
    cache.mkdir(parents=True, exist_ok=True)
    for platform in platforms:
        for requirement, prefix in bundled():
            shutil.copy2(platform_wheel(requirement, prefix, platform, cache), wheels)
    listed = sorted(f"./wheels/{p.name}" for p in wheels.glob("*.whl"))
    manifest = staging / "blender_manifest.toml"
    text = manifest.read_text()
    text = re.sub(r"^platforms = .*$", "platforms = " + json.dumps(platforms), text, flags=re.M)
    text = re.sub(
        r"^wheels = .*$", "wheels = [\n" + "".join(f'  "{w}",\n' for w in listed) + "]", text, flags=re.M
    )
    manifest.write_text(text)
    return staging


def build(out: Path, platforms: list[str]) -> list[Path]:
    staging = stage(out, platforms)
    tool = extension_tool()
    before = set(out.glob("liptrack-*.zip"))
    for old in before:
        old.unlink()
    args = [sys.executable, str(tool), "build", "--source-dir", str(staging), "--output-dir", str(out)]
    args.append("--split-platforms")  # zips named by platform, even for one
    proc = subprocess.run(args, capture_output=True, text=True)
    if proc.returncode:
        raise BuildError(f"blender_ext build failed: {proc.stdout[-800:]} {proc.stderr[-800:]}")
    zips = sorted(out.glob("liptrack-*.zip"))
    for z in zips:
        proc = subprocess.run([sys.executable, str(tool), "validate", str(z)], capture_output=True, text=True)
        if proc.returncode:
            raise BuildError(
                f"{z}: Blender's validator refused it: {proc.stdout[-800:]} {proc.stderr[-800:]}"
            )
    return zips


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--platform", action="append", choices=sorted(PLATFORMS), help="default: all four")
    ap.add_argument("--out", default=str(ROOT / "build"))
    args = ap.parse_args()
    try:
        zips = build(Path(args.out), args.platform or list(PLATFORMS))
    except BuildError as exc:
        print(f"build_extension: {exc}", file=sys.stderr)
        return 1
    for z in zips:
        print(f"{z} ({z.stat().st_size / 1e6:.1f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
