"""``coursekit driving watch``: a GIF of a driver on a track.

Wire it into the main parser with ``add_parser(subparsers)``::

    coursekit driving watch --track oval --out drive.gif --steps 400 --driver expert
"""

from __future__ import annotations

import sys

__all__ = ["add_parser"]


def _watch(args) -> int:
    from coursekit.cli import check_output_path
    from coursekit.driving.camera import Camera
    from coursekit.driving.render import save_gif
    from coursekit.driving.tracks import get_track

    try:
        check_output_path(args.out, ("gif",), "a .gif file")
        track = get_track(args.track)
        camera = Camera(height=args.height, width=args.width)
        path = save_gif(args.out, driver=args.driver, track=track, steps=args.steps,
                        every=args.every, seed=args.seed, camera=camera)
    except (ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    print(f"wrote {path} ({args.driver} on {track.name}, up to {args.steps} steps of 0.05 s, "
          f"one picture every {args.every} steps)")
    return 0


def add_parser(subparsers) -> None:
    """Add the ``driving`` command (with ``watch``) to an argparse subparsers object."""
    from coursekit.driving.render import DRIVERS
    from coursekit.driving.tracks import NAMED_TRACKS

    driving = subparsers.add_parser("driving", help="the driving simulator: watch a driver")
    dsub = driving.add_subparsers(dest="driving_command", required=True)
    watch = dsub.add_parser("watch", help="write a GIF of a driver on a track")
    watch.add_argument("--track", default="oval",
                       help=f"a named track ({', '.join(NAMED_TRACKS)}) or a seed (an integer) "
                            f"for a random track (default oval)")
    watch.add_argument("--out", required=True, help="output file, e.g. drive.gif")
    watch.add_argument("--steps", type=int, default=400,
                       help="simulated steps of 0.05 s (default 400: 20 s)")
    watch.add_argument("--every", type=int, default=2,
                       help="steps per picture (default 2: a 10 fps GIF in real time)")
    watch.add_argument("--driver", choices=DRIVERS, default="expert",
                       help="expert (pure pursuit), noisy-expert (noise and swerves) or "
                            "straight (default expert)")
    watch.add_argument("--seed", type=int, default=0, help="seed of the start and the noise")
    watch.add_argument("--height", type=int, default=32, help="camera height in pixels")
    watch.add_argument("--width", type=int, default=64, help="camera width in pixels")
    watch.set_defaults(func=_watch)
