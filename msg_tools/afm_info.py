"""``msg-tools afm-info``: what an AFM file holds (format, channels, shape, pixel size, heights)."""
from __future__ import annotations

import argparse
import json
import sys

from .afm import FORMATS, AfmFileError, AfmReaderMissingError, read_scan

EPILOG = """\
Formats by suffix: {formats}.

Heights are printed in nm as the file stores them, the pixel size in nm (dy x dx) from the file's
own metadata; row 0 is the top row of the image as Gwyddion displays it. A plain grid (.npy, .csv,
.txt) needs --pixel-nm or a sidecar <stem>.json with {{"pixel_nm": ...}}.

Exit status: 0 read, 2 not readable (not what its suffix says, truncated, no height channel, bad
arguments: one line on stderr), 3 the format's optional reader library is missing
(pip install '.[afm]').

Example:  msg-tools afm-info ../shared/fixtures/afm/sample_0.ibw --channel ZSensorTrace"""


def add_parser(subparsers) -> None:
    """Register ``afm-info``."""
    formats = ", ".join(f"{'/'.join(f.suffixes)} ({f.instrument})" for f in FORMATS)
    parser = subparsers.add_parser(
        "afm-info", help="show the height channel of an AFM file (.gwy .ibw .spm .jpk .top .npy .csv)",
        description="Read an AFM instrument file and print its format, channels, shape, pixel size (nm) "
                    "and height range (nm).",
        epilog=EPILOG.format(formats=formats), formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("file", help="the AFM file")
    parser.add_argument("--channel", default=None,
                        help="channel name as the file names it (default: the first height channel, trace first)")
    parser.add_argument("--pixel-nm", type=float, nargs="+", metavar="NM", default=None,
                        help="plain grids only: nm per pixel, one value or dy dx")
    parser.add_argument("--json", action="store_true", help="print one JSON object instead of the table")
    parser.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Print the summary of ``args.file``; one error line and status 2 (3: library missing) otherwise."""
    pixel = None
    if args.pixel_nm is not None:
        if len(args.pixel_nm) not in (1, 2) or min(args.pixel_nm) <= 0:
            print("afm-info: --pixel-nm takes one or two positive numbers (dy dx)", file=sys.stderr)
            return 2
        pixel = tuple(args.pixel_nm) if len(args.pixel_nm) == 2 else args.pixel_nm[0]
    try:
        scan = read_scan(args.file, args.channel, pixel_nm=pixel)
    except AfmReaderMissingError as exc:
        print(f"afm-info: {exc}", file=sys.stderr)
        return 3
    except AfmFileError as exc:
        print(f"afm-info: {exc}", file=sys.stderr)
        return 2
    if args.json:
        h = scan.height_nm
        print(json.dumps({"file": str(scan.source), "format": scan.format, "channel": scan.channel,
                          "channels": list(scan.channels), "shape": list(scan.shape),
                          "pixel_nm": list(scan.pixel_nm), "height_min_nm": float(h.min()),
                          "height_max_nm": float(h.max()), "height_mean_nm": float(h.mean())}))
    else:
        print(scan.summary())
    return 0
