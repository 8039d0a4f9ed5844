#!/usr/bin/env python3
"""load_curve.png from a curve.csv (the Rust host's columns): top panel q against the axial
strain (blue), bottom panel the volumetric strain against the axial strain (red), each with its
zero line and grid lines at every 0.5 % of axial strain. Standard library only (zlib PNG, no
fonts: the ranges are printed to standard output).

usage: plot_curve.py curve.csv load_curve.png
"""
import csv
import struct
import sys
import zlib

WIDTH, HEIGHT, MARGIN = 640, 480, 30


def read(path):
    with open(path) as f:
        rows = list(csv.DictReader(f))
    ea = [float(r["axial_strain"]) for r in rows]
    q = [float(r["deviatoric_stress_Pa"]) for r in rows]
    ev = [float(r["volumetric_strain"]) for r in rows]
    return ea, q, ev


def png(path, pix):
    raw = b"".join(b"\x00" + bytes(row) for row in pix)

    def chunk(tag, data):
        c = struct.pack(">I", len(data)) + tag + data
        return c + struct.pack(">I", zlib.crc32(tag + data) & 0xFFFFFFFF)

    with open(path, "wb") as f:
        f.write(b"\x89PNG\r\n\x1a\n")
        f.write(chunk(b"IHDR", struct.pack(">IIBBBBB", WIDTH, HEIGHT, 8, 2, 0, 0, 0)))
        f.write(chunk(b"IDAT", zlib.compress(raw, 9)))
        f.write(chunk(b"IEND", b""))


def main():
    ea, q, ev = read(sys.argv[1])
    pix = [bytearray([255] * (3 * WIDTH)) for _ in range(HEIGHT)]

    def put(x, y, c):
        if 0 <= x < WIDTH and 0 <= y < HEIGHT:
            pix[y][3 * x : 3 * x + 3] = bytes(c)

    def line(x0, y0, x1, y1, c, w=1):
        n = max(abs(x1 - x0), abs(y1 - y0), 1)
        for i in range(n + 1):
            x = round(x0 + (x1 - x0) * i / n)
            y = round(y0 + (y1 - y0) * i / n)
            for dx in range(-(w // 2), w - w // 2):
                for dy in range(-(w // 2), w - w // 2):
                    put(x + dx, y + dy, c)

    xmax = max(max(ea), 1e-12)
    panels = [(q, (30, 80, 200), MARGIN, HEIGHT // 2 - MARGIN // 2),
              (ev, (200, 40, 40), HEIGHT // 2 + MARGIN // 2, HEIGHT - MARGIN)]
    for ys, col, top, bot in panels:
        lo, hi = min(min(ys), 0.0), max(max(ys), 0.0)
        if hi - lo <= 0:
            hi = lo + 1.0
        sx = lambda v: round(MARGIN + (WIDTH - 2 * MARGIN) * v / xmax)
        sy = lambda v: round(bot - (bot - top) * (v - lo) / (hi - lo))
        step = 0.005
        k = 0
        while k * step <= xmax * (1 + 1e-9):
            line(sx(k * step), top, sx(k * step), bot, (225, 225, 225))
            k += 1
        line(sx(0), top, sx(0), bot, (0, 0, 0))
        line(sx(0), sy(0), sx(xmax), sy(0), (0, 0, 0))
        for i in range(1, len(ea)):
            line(sx(ea[i - 1]), sy(ys[i - 1]), sx(ea[i]), sy(ys[i]), col, 2)
    png(sys.argv[2], pix)
    print(
        f"load_curve.png: axial strain 0..{xmax:.4g}, q {min(q):.4g}..{max(q):.4g} Pa, "
        f"volumetric strain {min(ev):.4g}..{max(ev):.4g}"
    )


if __name__ == "__main__":
    main()
