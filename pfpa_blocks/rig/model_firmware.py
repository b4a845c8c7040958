"""The firmware compiled for one rig model file, beside the default build (layer ``rig``).

SMC and PIDSMC on the firmware run on per-ADC-code tables generated for one plant
(``firmware/tools/gen_model_tables.py``); START refuses any other model. For an identified
rig the documented route is::

    python firmware/tools/gen_model_tables.py --model my_rig.json
    make -C firmware

which rewrites the committed ``firmware/pfpa_rig/model_tables.h``. :func:`build_model_firmware`
takes the same two steps in a directory of its own (a copy of the sketch, the generator's
``--out`` there, ``make`` with that sketch and build directory), so the default firmware
and the FIL's default ELF stay as they are::

    elf = build_model_firmware("my_rig.json", "build/my_rig")
    with FilRig(elf=elf, plant=true_plant) as rig:
        rig.run("pidsmc", plant=load_rig_model("my_rig.json").plant)
"""
from __future__ import annotations

import shutil
import sys
from pathlib import Path

from .fil import ELF, FIRMWARE_DIR, build, run_build_step

#: The table generator (a script: the firmware's build reads its output).
GENERATOR = FIRMWARE_DIR / "tools" / "gen_model_tables.py"
#: The sketch's directory name (the Makefile's SKETCH).
SKETCH = "pfpa_rig"


def build_model_firmware(model_file, directory) -> Path:
    """Build the firmware ELF whose SMC/PIDSMC tables are a rig model file's.

    Parameters
    ----------
    model_file : path-like
        A rig model file (:func:`pfpa_blocks.rig.model_file.load_rig_model`).
    directory : path-like
        Where the sketch copy and its build go (created).

    Returns
    -------
    Path
        ``directory/build/pfpa_rig.elf``.

    Raises
    ------
    FilUnavailable
        The generator or the build failed (its output in the message), or the AVR
        toolchain is missing.
    """
    directory = Path(directory).resolve()
    build()                          # the default build: its compiled Arduino core is reused
    src = directory / SKETCH
    if src.exists():
        shutil.rmtree(src)
    shutil.copytree(FIRMWARE_DIR / SKETCH, src)
    run_build_step([sys.executable, GENERATOR, "--model", Path(model_file).resolve(),
          "--out", src / "model_tables.h"])
    out = directory / "build"
    core = ELF.parent / "core"
    if core.is_dir() and not (out / "core").exists():
        # copy2 keeps the objects' times, so make sees the core as up to date
        shutil.copytree(core, out / "core", copy_function=shutil.copy2)
        shutil.copy2(ELF.parent / "core.a", out / "core.a")
    run_build_step(["make", "-C", FIRMWARE_DIR, f"SRC_DIR={src}", f"BUILD={out}",
          f"{out}/{SKETCH}.elf"])
    return out / f"{SKETCH}.elf"
