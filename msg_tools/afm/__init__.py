"""Real AFM files in: read the height channel of an instrument file into nm, in one orientation.

>>> from msg_tools.afm import read_scan
>>> scan = read_scan("sample_0.ibw")          # doctest: +SKIP
>>> scan.height_nm.shape, scan.pixel_nm        # doctest: +SKIP
((512, 512), (1.5655577299412915, 1.5655577299412915))

Formats (by suffix; ``FORMATS`` lists the library and licence of each): Gwyddion ``.gwy``
(gwyfile), Asylum/Igor ``.ibw`` (igor2), Bruker Nanoscope ``.spm``/``.001`` (own reader of the
documented header), JPK ``.jpk`` (tifffile), WSxM ``.top``/``.stp`` (own reader), plain
``.npy``/``.csv``/``.txt`` grids with a stated pixel size. Writers (for the virtual lab and tests):
``.gwy``, ``.top``/``.stp``, ``.spm``, plain grids.

Orientation: ``height_nm[0, 0]`` is the top-left pixel of the image as Gwyddion displays it (row 0 =
top row, column 0 = left column) for every format; ``pixel_nm = (dy_nm, dx_nm)``. See
:mod:`msg_tools.afm.scan` and docs/afm.md.

The reader libraries are the optional extra ``pip install '.[afm]'`` and are imported only when a
file of their format is read.
"""
from .formats import FORMATS, WRITABLE_SUFFIXES, FormatInfo, format_of, read_scan, write_scan
from .scan import AfmFileError, AfmReaderMissingError, AfmScan

__all__ = ["AfmScan", "AfmFileError", "AfmReaderMissingError", "read_scan", "write_scan", "FORMATS",
           "FormatInfo", "format_of", "WRITABLE_SUFFIXES"]
