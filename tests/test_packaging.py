"""liptrack installed from its wheel, outside the checkout: the bundled rig, its mapping
tables and the face detector's model come with it, so the loop and the FAPs work as in the
checkout."""

from __future__ import annotations

import importlib.util
import subprocess
import sysconfig
import venv
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_a_wheel_install_finds_the_rig_its_tables_and_the_detector(tmp_path):
    spec = importlib.util.spec_from_file_location("build_extension", ROOT / "scripts" / "build_extension.py")
    build_extension = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(build_extension)
    wheel = build_extension.checkout_wheel(tmp_path / "wheels")
    # A fresh environment holding that wheel; its dependencies are this one's (a path, not
    # this environment's editable install of the checkout, which a .pth of its own would add).
    env = tmp_path / "env"
    venv.create(env, with_pip=False)
    python = env / "bin" / "python"
    purelib = Path(
        subprocess.run(
            [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"],
            check=True,
            capture_output=True,
            text=True,
        ).stdout.strip()
    )
    # Installed as pip lays a wheel out (its packages in purelib, its .data/data in the
    # prefix), by hand: this environment's pip would uninstall the checkout's editable install.
    with zipfile.ZipFile(wheel) as archive:
        for member in archive.namelist():
            parts = Path(member).parts
            if parts[0].endswith(".data") and parts[1] == "data":
                target = env.joinpath(*parts[2:])
            else:
                target = purelib / member
            target.parent.mkdir(parents=True, exist_ok=True)
            target.write_bytes(archive.read(member))
    (purelib / "dependencies.pth").write_text(sysconfig.get_paths()["purelib"] + "\n")
    check = """
import liptrack, pathlib, sys
from liptrack.analysis.face import MODEL
from liptrack.model.retarget import load_mapping
from liptrack.model.rig import DEFAULT_RIG, load_rig
assert pathlib.Path(liptrack.__file__).is_relative_to(sys.prefix), liptrack.__file__
assert DEFAULT_RIG.is_relative_to(pathlib.Path(sys.prefix) / "share" / "liptrack" / "rigs"), DEFAULT_RIG
rig = load_rig(DEFAULT_RIG)
table = load_mapping("default")
assert MODEL.exists() and set(table.names) <= set(rig.shape_names) and load_mapping("arkit").names
print("ok", len(rig.points))
"""
    done = subprocess.run([python, "-c", check], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0 and done.stdout.startswith("ok"), done.stderr[-2000:]
