"""Convert a scene file (anything ``softocc.scene.load`` reads) to a 3D Studio .3ds file.

    python tools/export_3ds.py scenes/model3ds.toml -o scenes/model3ds.3ds

The writer is ``softocc.scene.tds_write`` (its docstring says what the format keeps).
"""

from __future__ import annotations

import argparse
import sys

from softocc.scene import SceneError, load
from softocc.scene.tds_write import scene_to_3ds


def main(argv: list[str] | None = None) -> int:
    """Command line: convert a scene file (anything ``softocc.scene.load`` reads) to .3ds."""
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene", help="scene file (.toml, .3ds, .obj, ...)")
    ap.add_argument("-o", "--output", required=True, help=".3ds file to write")
    args = ap.parse_args(argv)
    try:
        scene = load(args.scene)
    except SceneError as e:
        print(f"export_3ds: {e}", file=sys.stderr)
        return 2
    out = scene_to_3ds(scene, args.output)
    print(f"wrote {out} ({out.stat().st_size} bytes): {scene.summary()}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
