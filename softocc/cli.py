"""The ``softocc`` command."""

from __future__ import annotations

import argparse
import sys


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit code (0 ok, 2 bad input)."""
    ap = argparse.ArgumentParser(prog="softocc", description="GL-exact software occlusion "
                                 "queries: demos and tools.")
    sub = ap.add_subparsers(dest="cmd", required=True)
    demo = sub.add_parser("demo", help="draw an occluder, print a query count, write a PNG")
    demo.add_argument("-o", "--output", default="demo.png", help="PNG to write")
    demo.add_argument("--size", type=int, default=256, help="framebuffer side in pixels")
    args = ap.parse_args(argv)
    if args.cmd == "demo":
        from .demo import run_demo

        if not 8 <= args.size <= 4096:
            print(f"softocc: --size must lie in [8, 4096], got {args.size}", file=sys.stderr)
            return 2
        r = run_demo(args.output, args.size)
        print(f"samples passed: {r['passed']} of {r['unoccluded']} unoccluded light fragments "
              f"(visibility {r['visibility']:.4f}); passing fragments written to {r['png']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
