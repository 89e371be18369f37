"""Render synthetic indoor sequences to disk in the 7-Scenes layout (the world of MonoIndoor Sec. 1's two challenges).

    python data_scripts/make_synthetic.py --out data/synthetic/train --scenes 8 --frames 60 \\
        --height 96 --width 128 --mode handheld --seed 0 [--split train] [--stride 2] [--overwrite]

A thin CLI over ``mi_lib.data.synthetic.writer.write_sequences``: one ``seq-XX`` folder per scene (frame-XXXXXX.color.png,
.depth.png uint16 mm, .pose.txt camera-to-world, camera-intrinsics.txt), each written under a hidden temporary name
and renamed when complete, then ``<Split>Split.txt`` and, last, the manifest ``synthetic.json``. Until the write is
complete the folder holds ``.synthetic.incomplete.json`` and the reader refuses it (after Ctrl-C or a kill, re-run with
``--overwrite``); ``--overwrite`` also removes the ``seq-XX`` folders of an earlier write (listed in its manifest) that
this one does not make, so a folder never mixes two writes. Read it back with
``mi_lib.data.sevenscenes.SevenScenesDataset(DIR, height=H, width=W)``. User errors: one line on stderr, exit 2;
Ctrl-C: one line, exit 130.
"""
from __future__ import annotations

import argparse
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, ROOT)


def _synthetic():
    """``(MODES, SPLITS, write_sequences)`` of the synthetic world, imported here so that this script loads the
    renderer's needs only (torch, numpy, cv2, mi_lib.geometry, mi_lib.data), not the networks."""
    from mi_lib.data.synthetic.scene import SPLITS
    from mi_lib.data.synthetic.trajectory import MODES
    from mi_lib.data.synthetic.writer import write_sequences
    return MODES, SPLITS, write_sequences


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        print(f"make_synthetic: error: {message}", file=sys.stderr)
        sys.exit(2)


def main(argv=None) -> int:
    MODES, SPLITS, write_sequences = _synthetic()
    p = _Parser(description=__doc__.splitlines()[0])
    p.add_argument("--out", required=True, help="output folder (one split per folder)")
    p.add_argument("--scenes", type=int, required=True, help="number of scenes (one sequence each)")
    p.add_argument("--frames", type=int, required=True, help="kept frames per sequence")
    p.add_argument("--height", type=int, default=96)
    p.add_argument("--width", type=int, default=128)
    p.add_argument("--mode", default="handheld", help=f"one of {', '.join(MODES)}")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--split", default="train", help=f"one of {', '.join(SPLITS)} (disjoint scenes)")
    p.add_argument("--stride", type=int, default=None, help="keep every n-th rendered frame (mode default 2)")
    p.add_argument("--trans-per-frame", type=float, default=None, help="metres per rendered frame")
    p.add_argument("--rot-per-frame", type=float, default=None, help="median degrees per rendered frame")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing seq-XX folders (and remove those of an earlier write not made again)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    a = p.parse_args(argv)
    paths = write_sequences(a.out, a.scenes, a.frames, a.height, a.width, mode=a.mode, seed=a.seed, split=a.split,
                            stride=a.stride, trans_per_frame=a.trans_per_frame, rot_per_frame=a.rot_per_frame,
                            overwrite=a.overwrite, progress=not a.quiet)
    print(f"wrote {len(paths)} sequences x {a.frames} frames to {a.out}", file=sys.stderr)
    return 0


def cli(argv=None) -> None:
    try:
        code = main(argv)
    except KeyboardInterrupt:
        print("make_synthetic: interrupted; the folder is marked incomplete (readers refuse it): re-run with "
              "--overwrite", file=sys.stderr)
        sys.exit(130)
    except (ValueError, OSError) as e:  # OSError: a missing or read-only folder, a full disk
        print(f"make_synthetic: error: {str(e).splitlines()[0] if str(e) else type(e).__name__}", file=sys.stderr)
        sys.exit(2)
    sys.exit(code)


if __name__ == "__main__":
    cli()
