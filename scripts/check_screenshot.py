#!/usr/bin/env python3
"""Checks that a screenshot of a rendered report is not blank (standard library only).

usage:   python3 scripts/check_screenshot.py SHOT.png [MIN_INK_FRACTION]
example: scripts/screenshot_report.sh /tmp/q /tmp/q.png 1200x3000
         python3 scripts/check_screenshot.py /tmp/q.png

A page that failed to render (blank, or one flat colour) has almost no "ink". This decodes the
PNG (8-bit greyscale, RGB or RGBA, any filter, not interlaced), and requires that at least
MIN_INK_FRACTION (default 0.02) of the pixels differ from the most common colour, that ink
appears in the top, middle and bottom thirds (the whole page rendered, not just a header), and
that the image holds at least 16 distinct colours (text, tables and figures, not one box).
Exit 0 and one summary line when it passes; exit 1 naming what is wrong otherwise.
"""

import struct
import sys
import zlib
from collections import Counter


def fail(msg):
    print(f"error: {msg}", file=sys.stderr)
    sys.exit(1)


def decode_png(path):
    """Returns (width, height, channels, rows) with rows as bytes per row (unfiltered)."""
    try:
        data = open(path, "rb").read()
    except OSError as e:
        fail(f"{path}: {e.strerror}")
    if data[:8] != b"\x89PNG\r\n\x1a\n":
        fail(f"{path}: not a PNG file")
    pos, idat, ihdr = 8, [], None
    while pos + 8 <= len(data):
        (length,) = struct.unpack(">I", data[pos : pos + 4])
        kind = data[pos + 4 : pos + 8]
        body = data[pos + 8 : pos + 8 + length]
        pos += 12 + length
        if kind == b"IHDR":
            ihdr = struct.unpack(">IIBBBBB", body)
        elif kind == b"IDAT":
            idat.append(body)
        elif kind == b"IEND":
            break
    if ihdr is None or not idat:
        fail(f"{path}: truncated PNG (no IHDR or IDAT)")
    width, height, depth, ctype, _, _, interlace = ihdr
    channels = {0: 1, 2: 3, 4: 2, 6: 4}.get(ctype)
    if depth != 8 or channels is None or interlace:
        fail(f"{path}: unsupported PNG (bit depth {depth}, colour type {ctype}, interlace {interlace})")
    try:
        raw = zlib.decompress(b"".join(idat))
    except zlib.error as e:
        fail(f"{path}: corrupt image data ({e})")
    stride = width * channels
    if len(raw) != height * (stride + 1):
        fail(f"{path}: image data has {len(raw)} bytes, expected {height * (stride + 1)}")
    rows, prev = [], bytearray(stride)
    for y in range(height):
        f = raw[y * (stride + 1)]
        line = bytearray(raw[y * (stride + 1) + 1 : (y + 1) * (stride + 1)])
        bpp = channels
        if f == 1:
            for i in range(bpp, stride):
                line[i] = (line[i] + line[i - bpp]) & 255
        elif f == 2:
            for i in range(stride):
                line[i] = (line[i] + prev[i]) & 255
        elif f == 3:
            for i in range(stride):
                left = line[i - bpp] if i >= bpp else 0
                line[i] = (line[i] + ((left + prev[i]) >> 1)) & 255
        elif f == 4:
            for i in range(stride):
                a = line[i - bpp] if i >= bpp else 0
                b = prev[i]
                c = prev[i - bpp] if i >= bpp else 0
                p = a + b - c
                pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                pred = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                line[i] = (line[i] + pred) & 255
        elif f != 0:
            fail(f"{path}: unknown PNG filter {f} in row {y}")
        rows.append(bytes(line))
        prev = line
    return width, height, channels, rows


def main():
    if len(sys.argv) < 2 or sys.argv[1] in ("-h", "--help"):
        print(__doc__.strip())
        sys.exit(0 if len(sys.argv) >= 2 else 2)
    path = sys.argv[1]
    min_ink = float(sys.argv[2]) if len(sys.argv) > 2 else 0.02
    width, height, ch, rows = decode_png(path)
    # Sample every 2nd pixel of every 2nd row: plenty for a page, and fast in pure Python.
    colours = Counter()
    thirds = [Counter(), Counter(), Counter()]
    for y in range(0, height, 2):
        row = rows[y]
        t = thirds[min(2, 3 * y // height)]
        for x in range(0, width, 2):
            px = row[x * ch : x * ch + min(ch, 3)]
            colours[px] += 1
            t[px] += 1
    total = sum(colours.values())
    background, bg_count = colours.most_common(1)[0]
    ink = 1.0 - bg_count / total
    if len(colours) < 16:
        fail(f"{path}: only {len(colours)} distinct colours: the page looks blank")
    if ink < min_ink:
        fail(f"{path}: {100 * ink:.2f}% of the pixels differ from the background, below {100 * min_ink:.2f}%: the page looks blank")
    for name, t in zip(("top", "middle", "bottom"), thirds):
        n = sum(t.values())
        if n and t[background] == n:
            fail(f"{path}: the {name} third of the page is empty")
    print(f"{path}: {width}x{height}, {len(colours)} colours, {100 * ink:.1f}% ink: rendered")


if __name__ == "__main__":
    main()
