"""Reading and writing MPEG-4 ASCII ``.fap`` files (the reference FBA encoder's text format).

The format, and every variant real files use, is described in
``../shared/mpeg4/fap_format.md``. In short::

    [# comment lines]
    <version> <name> <fps> <nframes>           header, once
    <68 mask flags 0/1>                        frame k: which FAPs follow
    <frame number> <values of masked FAPs>     FAP 1 = 4 fields, FAP 2 = 6 fields, others 1

The reader accepts every variant found in Xface, VREng and Greta files: CRLF line ends, tabs,
``#`` comment lines anywhere, version 2.0 or 2.1, header names containing spaces (or none),
69-token masks (Greta), FAP 1 as one field (Greta), frame numbers starting at 0 or 1, decimal
values, and a UTF-8 byte-order mark (what Windows editors write). Anything else malformed
raises :class:`autofdp.errors.FapFormatError` with a ``file:line`` message, and so do values no
face can take (:data:`MAX_FAPU`, :data:`MAX_AU`), a frame rate outside :data:`FPS_RANGE` and a
frame number beyond :data:`MAX_FRAME_NUMBER`: such a file is corrupt or in other units, and
playing it would write garbage (or fail half way, after the video was written).

The stream and its limits are :mod:`autofdp.animate.fapstream`, the reader
:mod:`autofdp.animate.fapread`, the writer and the summary :mod:`autofdp.animate.fapwrite`;
this module gathers their public names.

Arrays are indexed by FAP number: column ``j`` of ``values`` and ``mask`` is FAP ``j``
(column 0 is unused, so ``values[:, 3]`` is open_jaw). Low-level values are in the FAP's own
unit, FAPU/1024 or 1e-5 rad (AU), exactly as in the file; see ``autofdp/data/fap_table.csv``.
"""

from autofdp.animate.fapread import FPS_RANGE, MAX_FRAME_NUMBER, UNMASKED_POLICIES, read_fap
from autofdp.animate.fapstream import (
    EXPRESSION_FIELDS,
    EXPRESSION_RANGES,
    MAX_AU,
    MAX_FAPU,
    N_COLUMNS,
    N_FAPS,
    VISEME_FIELDS,
    VISEME_RANGES,
    FapStream,
)
from autofdp.animate.fapwrite import (
    WRITE_VERSION,
    FapInfo,
    fap_info,
    format_fap,
    format_info,
    write_fap,
)

__all__ = [
    "EXPRESSION_FIELDS", "EXPRESSION_RANGES", "FPS_RANGE", "MAX_AU", "MAX_FAPU",
    "MAX_FRAME_NUMBER", "N_COLUMNS", "N_FAPS", "UNMASKED_POLICIES", "VISEME_FIELDS",
    "VISEME_RANGES", "WRITE_VERSION", "FapInfo", "FapStream", "fap_info", "format_fap",
    "format_info", "read_fap", "write_fap",
]
