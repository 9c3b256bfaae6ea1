"""Slim the GPU machine's wheels so that the working tree plus ``carry`` stays under 64 MiB.

``../shared/tools/gpu-wheels.sh`` writes about 29 MB into ``.whl/`` (mujoco, mujoco-core,
mujoco-studio, mujoco-mjx, trimesh and viewer packages). Training and evaluation need only mujoco,
mujoco-core, mujoco-mjx and trimesh (mjx 3.17 imports it at start-up), and mjx's wheel carries
about 19 MB of test models. This copies the four into ``.whls/`` (git-ignored through
``.git/info/exclude``), mjx without its test data: about 12 MB. Run from the project root after
gpu-wheels.sh, then carry ``.whls``.
"""

from __future__ import annotations

import shutil
import sys
import zipfile
from pathlib import Path

KEEP = ("mujoco-", "mujoco_core-", "trimesh-")


def slim_mjx(src: Path, dst: Path) -> None:
    """Copy the mjx wheel without ``test_data`` (its RECORD lines dropped as well)."""
    with zipfile.ZipFile(src) as zin, zipfile.ZipFile(dst, "w", zipfile.ZIP_DEFLATED) as zout:
        for item in zin.infolist():
            if "/test_data/" in item.filename:
                continue
            data = zin.read(item.filename)
            if item.filename.endswith("RECORD"):
                data = b"\n".join(ln for ln in data.split(b"\n") if b"/test_data/" not in ln)
            zout.writestr(item, data)


def main(src: str = ".whl", dst: str = ".whls") -> None:
    src_dir, dst_dir = Path(src), Path(dst)
    wheels = sorted(src_dir.glob("*.whl"))
    if not wheels:
        sys.exit(f"no wheels in {src_dir}/: run bash ../shared/tools/gpu-wheels.sh first")
    shutil.rmtree(dst_dir, ignore_errors=True)
    dst_dir.mkdir()
    for whl in wheels:
        if whl.name.startswith("mujoco_mjx-"):
            slim_mjx(whl, dst_dir / whl.name)
        elif whl.name.startswith(KEEP):
            shutil.copy2(whl, dst_dir / whl.name)
    exclude = Path(".git/info/exclude")
    if exclude.exists() and "/.whls/" not in exclude.read_text().split():
        exclude.write_text(exclude.read_text() + "/.whls/\n")
    for whl in sorted(dst_dir.iterdir()):
        print(f"{whl.stat().st_size / 2**20:6.1f} MiB  {whl.name}")


if __name__ == "__main__":
    main(*sys.argv[1:])
