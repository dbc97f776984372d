"""``softocc animate SCENE --frames A:B -o DIR``: sample an animated scene frame by frame
(``softocc.animate.Animator``) and write one PNG per frame, an animated GIF (``--gif``), an
H.264 MP4 (``--mp4``, streamed frame by frame) and per-frame ``.npz`` vertex data
(``--vertex-data``), with a progress bar and one summary line per frame."""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:  # annotations only
    import numpy as np
    from imageio.core.format import Format


def add_parser(sub: argparse._SubParsersAction) -> None:
    """The ``animate`` subcommand's arguments."""
    from .cli import _int_or_auto

    a = sub.add_parser("animate", help="sample an animated scene frame by frame, write PNGs")
    a.add_argument("scene", help="a .toml scene with [[animation]] tables")
    a.add_argument("-o", "--output", required=True, metavar="DIR",
                   help="folder for frame_NNNN.png (made if missing)")
    a.add_argument("--frames", default=None, metavar="A:B[:STEP]",
                   help="frames A to B inclusive (default: the scene's whole frame range)")
    a.add_argument("--gif", action="store_true", help="also write DIR/animation.gif")
    a.add_argument("--mp4", action="store_true",
                   help="also write DIR/animation.mp4 (H.264; needs softocc[video])")
    a.add_argument("--fps", type=float, default=24.0,
                   help="frames per second of the GIF and the MP4")
    a.add_argument("--vertex-data", action="store_true",
                   help="also write DIR/frame_NNNN.npz (softocc.SampleResult.save_npz)")
    a.add_argument("--state", default=None, metavar="FILE",
                   help="resume from FILE if it exists, and save the state there each frame")
    a.add_argument("--method", choices=("hq", "lq", "lq5"), default="hq")
    a.add_argument("--resolution", type=_int_or_auto, default=32)
    a.add_argument("--estimator", choices=("ratio", "weighted", "weighted_ratio"),
                   default="ratio")
    a.add_argument("--backend", choices=("soft", "moderngl"), default="soft")
    a.add_argument("--mode", choices=("perspective", "global"), default=None)
    a.add_argument("--exposure", type=float, default=1.0, help="Reinhard exposure")
    a.add_argument("--quiet", action="store_true", help="no progress bar")


def parse_frames(text: str) -> range:
    """``A:B`` or ``A:B:STEP`` (integers, A <= B, STEP >= 1) as the range A..B inclusive."""
    parts = text.split(":")
    try:
        nums = [int(p) for p in parts]
    except ValueError:
        nums = []
    if len(nums) not in (2, 3) or nums[0] > nums[1] or (len(nums) == 3 and nums[2] < 1):
        raise ValueError(f"--frames: expected A:B or A:B:STEP (integers, A <= B, STEP >= 1), "
                         f"got {text!r}")
    return range(nums[0], nums[1] + 1, nums[2] if len(nums) == 3 else 1)


def run(args: argparse.Namespace) -> None:
    """Check the arguments, then sample and write every frame."""
    if args.resolution != "auto" and not 1 <= args.resolution <= 4096:
        raise ValueError(f"--resolution must lie in [1, 4096] or be 'auto', got "
                         f"{args.resolution}")
    if not 0 < args.exposure < float("inf"):
        raise ValueError(f"--exposure must be a positive number, got {args.exposure}")
    if not 0 < args.fps <= 100:
        raise ValueError(f"--fps must lie in (0, 100], got {args.fps}")
    which = parse_frames(args.frames) if args.frames else None
    out = Path(args.output)
    if out.exists() and not out.is_dir():
        raise ValueError(f"-o {out}: is not a directory")
    parent = next(d for d in (out, *out.parents) if d.exists())
    if not os.access(parent, os.W_OK | os.X_OK):
        raise ValueError(f"-o {out}: directory {parent} is not writable")
    if Path(args.scene).suffix.lower() != ".toml":
        raise ValueError(f"{args.scene}: animate reads .toml scene files")
    from .scene.animation import load_animated

    animated = load_animated(args.scene)
    if which is None:
        which = range(animated.frame_range[0], animated.frame_range[1] + 1)
    mode = args.mode or animated.base.mode
    images = animated.base.camera is not None
    if mode == "perspective" and not images:
        raise ValueError(f"{args.scene}: perspective mode needs a [camera] in the scene")
    for flag in ("gif", "mp4"):
        if getattr(args, flag) and not images:
            raise ValueError(f"{args.scene}: --{flag} needs a [camera] in the scene")
    if args.mp4:
        _ffmpeg()
    if not images and not args.vertex_data:
        raise ValueError(f"{args.scene}: the scene has no [camera] to render frames with; "
                         "give --vertex-data for per-frame .npz files")
    out.mkdir(parents=True, exist_ok=True)
    _frames(args, animated, which, mode, out, images)


def _frames(args: argparse.Namespace, animated, which: range, mode: str, out: Path,  # noqa: ANN001 - AnimatedScene
            images: bool) -> None:
    from skimage.io import imsave

    from . import shade
    from .animate import Animator

    options = {"method": args.method, "resolution": args.resolution,
               "estimator": args.estimator, "backend": args.backend, "mode": mode}
    state = Path(args.state) if args.state else None
    animator = (Animator.resume(state, animated, **options) if state and state.exists()
                else Animator(animated, **options))
    bar = None
    if not args.quiet and sys.stderr.isatty():
        from tqdm import tqdm

        bar = tqdm(total=len(which), desc="frames", unit="frame", leave=False)
    say = print if bar is None else bar.write
    gif = []
    mp4 = _mp4_writer(out / "animation.mp4", args.fps) if args.mp4 else None
    t0 = time.perf_counter()
    print(f"{args.scene}: frames {which.start}..{which.stop - 1} (step {which.step}), "
          f"{mode} mode, method {args.method}, R = {args.resolution}, -> {out}/")
    for f in animator.run(which):
        written = []
        if images:
            img = shade.render(f.scene, f.result, args.backend, args.exposure)
            png = out / f"frame_{f.frame:04d}.png"
            imsave(png, img, check_contrast=False)
            written.append(png.name)
            if args.gif:
                gif.append(img)
            if mp4 is not None:
                mp4.append_data(_even(img))
        if args.vertex_data:
            written.append(f.result.save_npz(out / f"frame_{f.frame:04d}.npz", f.scene).name)
        if state is not None:
            animator.save(state)
        say(f"  frame {f.frame}: {f.how}, {f.reused} pairs reused, {f.recomputed} "
            f"recomputed, {f.seconds:.2f} s -> {', '.join(written)}")
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    if mp4 is not None:
        mp4.close()
        print(f"  mp4: {out / 'animation.mp4'}")
    if gif:
        import imageio.v3 as iio

        # The pillow plugin takes each frame's duration in milliseconds; loop 0: for ever.
        iio.imwrite(out / "animation.gif", gif, duration=1000.0 / args.fps, loop=0)
        print(f"  gif: {out / 'animation.gif'}")
    print(f"  {len(which)} frames in {time.perf_counter() - t0:.2f} s")


def _ffmpeg() -> None:
    """Fail before any sampling when the MP4 encoder is missing."""
    try:
        import imageio_ffmpeg

        imageio_ffmpeg.get_ffmpeg_exe()
    except (ImportError, RuntimeError) as e:
        raise ValueError(f"--mp4 needs ffmpeg through imageio-ffmpeg: pip install "
                         f"softocc[video] ({e})") from None


def _mp4_writer(path: Path, fps: float) -> Format.Writer:
    """An H.264 writer taking one frame at a time (frames never all held in memory)."""
    import imageio.v2 as iio2

    # macro_block_size 1: frames are padded to even sizes by ``_even`` (yuv420p needs
    # them) rather than rescaled by imageio.
    return iio2.get_writer(path, format="FFMPEG", fps=fps, codec="libx264", quality=8,
                           macro_block_size=1, pixelformat="yuv420p")


def _even(img: np.ndarray) -> np.ndarray:
    """``img`` (H, W, C) with its last row and column repeated where H or W is odd."""
    import numpy as np

    h, w = img.shape[:2]
    return np.pad(img[..., :3], ((0, h % 2), (0, w % 2), (0, 0)), mode="edge")
