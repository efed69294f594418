#!/usr/bin/python3
"""Writes a campaign's RESULTS/report.html: one self-contained HTML file (inline CSS, plots as
inline SVG, thumbnails as base64 PNG; no external URLs, no scripts).

  report.py --results R [--started EPOCH] [--finished EPOCH] [--plants CSV] [--phytomers CSV]
            [--out FILE]

It holds a campaign summary (scans, successes, failures, total time), per-plot strip plots of
stem diameter, plant height, leaf angle and leaf length (from plants.csv / phytomers.csv; a note
instead while the tables are header-only), one card per plant with a side-view thumbnail of
WORK/phenotype/phytomers.ply coloured by phytomer (else WORK/reconstruct/cloud.ply coloured by
height, said so on the card) and its traits, and the failures table from failures.csv.
Everything taken from files is HTML-escaped. Called by `scripts/phenopod run` at the end.
Stable hooks for tests: data-plant-count, data-failure-count, data-scan-count on <body>;
class "plant" per plant card, class "failure" per failures-table row.
"""
import argparse
import base64
import csv
import html
import json
import os
import struct
import sys
import time
import zlib

try:
    import numpy as np
except ImportError:  # thumbnails need numpy; the rest of the report does not
    np = None

TRAITS = [  # (table, column, title, unit)
    ("plants", "stem_diameter_mean_mm", "Stem diameter (mean)", "mm"),
    ("plants", "plant_height_cm", "Plant height", "cm"),
    ("phytomers", "leaf_angle_deg", "Leaf angle", "deg"),
    ("phytomers", "leaf_length_cm", "Leaf length", "cm"),
]
CARD_TRAITS = [("plant_height_cm", "height", "cm"), ("stem_diameter_mean_mm", "stem diameter", "mm"),
               ("node_count", "nodes", ""), ("leaf_count", "leaves", ""),
               ("leaf_area_total_cm2", "leaf area", "cm\u00b2"), ("status", "status", "")]
PALETTE = [(230, 25, 75), (60, 180, 75), (0, 130, 200), (245, 130, 48), (145, 30, 180),
           (70, 240, 240), (240, 50, 230), (210, 245, 60), (0, 128, 128), (170, 110, 40),
           (128, 0, 0), (0, 0, 128), (128, 128, 0), (255, 215, 0)]
NO_PHYTOMER = (170, 170, 170)

e = html.escape


# ----------------------------------------------------------------------------- inputs
def read_csv(path):
    try:
        with open(path, newline="", encoding="utf-8", errors="replace") as f:
            return list(csv.DictReader(f))
    except (OSError, csv.Error):
        return []


def read_json(path, default):
    try:
        with open(path) as f:
            return json.load(f)
    except (OSError, ValueError):
        return default


def num(v):
    try:
        x = float(v)
    except (TypeError, ValueError):
        return None
    return x if x == x and abs(x) != float("inf") else None


# --------------------------------------------------------------------------------- PLY
PLY_TYPES = {"char": "i1", "int8": "i1", "uchar": "u1", "uint8": "u1", "short": "i2",
             "int16": "i2", "ushort": "u2", "uint16": "u2", "int": "i4", "int32": "i4",
             "uint": "u4", "uint32": "u4", "float": "f4", "float32": "f4", "double": "f8",
             "float64": "f8"}


def read_ply(path, max_points=200000):
    """Vertex element of a binary (little or big endian) PLY as a numpy structured array."""
    with open(path, "rb") as f:
        if f.readline().strip() != b"ply":
            raise ValueError("not a PLY file")
        fmt, elements, cur = None, [], None
        while True:
            line = f.readline()
            if not line:
                raise ValueError("no end_header")
            w = line.decode("ascii", "replace").split()
            if not w or w[0] in ("comment", "obj_info"):
                continue
            if w[0] == "end_header":
                break
            if w[0] == "format":
                fmt = w[1]
            elif w[0] == "element":
                cur = [w[1], int(w[2]), []]
                elements.append(cur)
            elif w[0] == "property":
                if w[1] == "list":
                    raise ValueError("list properties are not supported")
                cur[2].append((w[2], PLY_TYPES[w[1]]))
        if fmt not in ("binary_little_endian", "binary_big_endian"):
            raise ValueError("format %s not supported" % fmt)
        end = "<" if fmt == "binary_little_endian" else ">"
        for name, count, props in elements:
            dt = np.dtype([(p, end + t) for p, t in props])
            if name == "vertex":
                data = np.frombuffer(f.read(dt.itemsize * count), dtype=dt, count=count)
                if count > max_points:
                    data = data[np.linspace(0, count - 1, max_points).astype(np.int64)]
                return data
            f.seek(dt.itemsize * count, 1)
    raise ValueError("no vertex element")


# ------------------------------------------------------------------------------- render
def png_bytes(rgb):
    """numpy uint8 HxWx3 -> PNG bytes (filter 0 rows, zlib)."""
    h, w, _ = rgb.shape
    raw = b"".join(b"\x00" + rgb[y].tobytes() for y in range(h))

    def chunk(tag, data):
        return struct.pack(">I", len(data)) + tag + data + struct.pack(
            ">I", zlib.crc32(tag + data) & 0xFFFFFFFF)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0))
            + chunk(b"IDAT", zlib.compress(raw, 9)) + chunk(b"IEND", b""))


def ramp(t):
    """0..1 -> blue-green-yellow (viridis-like) colours, uint8 Nx3."""
    stops = np.array([[68, 1, 84], [59, 82, 139], [33, 145, 140], [94, 201, 98], [253, 231, 37]],
                     dtype=np.float64)
    t = np.clip(t, 0, 1) * (len(stops) - 1)
    i = np.minimum(t.astype(np.int64), len(stops) - 2)
    f = (t - i)[:, None]
    return (stops[i] * (1 - f) + stops[i + 1] * f).astype(np.uint8)


def render_side(x, z, depth, colours, width=150, height=200, splat=2):
    """Orthographic side view: x right, z up; nearest point (smallest depth) wins per pixel."""
    img = np.full((height, width, 3), 255, dtype=np.uint8)
    if len(x) == 0:
        return img
    margin = 6
    span = max(float(x.max() - x.min()), float(z.max() - z.min()), 1e-9)
    scale = min((width - 2 * margin) / span, (height - 2 * margin) / span)
    cx, cz = (x.max() + x.min()) / 2, (z.max() + z.min()) / 2
    px = np.round(width / 2 + (x - cx) * scale).astype(np.int64)
    py = np.round(height / 2 - (z - cz) * scale).astype(np.int64)
    order = np.argsort(depth, kind="stable")
    px, py, col = px[order], py[order], colours[order]
    offs = [(dx, dy) for dy in range(splat) for dx in range(splat)]
    ax = np.concatenate([px + dx for dx, dy in offs])
    ay = np.concatenate([py + dy for dx, dy in offs])
    ac = np.concatenate([col] * len(offs))
    rank = np.concatenate([np.arange(len(px))] * len(offs))
    ok = (ax >= 0) & (ax < width) & (ay >= 0) & (ay < height)
    ax, ay, ac, rank = ax[ok], ay[ok], ac[ok], rank[ok]
    key = ay * width + ax
    o = np.lexsort((rank, key))           # per pixel, nearest first
    key, ac = key[o], ac[o]
    first = np.ones(len(key), dtype=bool)
    first[1:] = key[1:] != key[:-1]
    img.reshape(-1, 3)[key[first]] = ac[first]
    return img


def thumbnail(work):
    """(data URI or None, caption) for a scan's work folder."""
    if np is None:
        return None, "no thumbnail: numpy is not available to /usr/bin/python3"
    seg = os.path.join(work, "phenotype", "phytomers.ply")
    cloud = os.path.join(work, "reconstruct", "cloud.ply")
    for path, mode in ((seg, "phytomer"), (cloud, "height")):
        if not os.path.exists(path):
            continue
        try:
            v = read_ply(path)
            names = v.dtype.names or ()
            if not {"x", "y", "z"} <= set(names) or (mode == "phytomer" and "phytomer" not in names):
                raise ValueError("missing x y z%s" % (" phytomer" if mode == "phytomer" else ""))
            x, y, z = (v[c].astype(np.float64) for c in ("x", "y", "z"))
            ok = np.isfinite(x) & np.isfinite(y) & np.isfinite(z)
            x, y, z, v = x[ok], y[ok], z[ok], v[ok]
            if mode == "phytomer":
                ph = v["phytomer"].astype(np.int64)
                pal = np.array(PALETTE, dtype=np.uint8)
                col = np.where((ph > 0)[:, None], pal[(np.maximum(ph, 1) - 1) % len(pal)],
                               np.array(NO_PHYTOMER, dtype=np.uint8))
                n = len(np.unique(ph[ph > 0]))
                cap = "phenotype/phytomers.ply, side view, coloured by phytomer (%d phytomer%s, grey = none)" % (
                    n, "" if n == 1 else "s")
            else:
                t = (z - z.min()) / max(float(z.max() - z.min()), 1e-9) if len(z) else z
                col = ramp(t)
                cap = "no phytomers.ply yet: reconstruct/cloud.ply, side view, coloured by height"
            img = render_side(x, z, y, col)
            return ("data:image/png;base64," + base64.b64encode(png_bytes(img)).decode("ascii"),
                    "%s; %d points" % (cap, len(x)))
        except (OSError, ValueError, KeyError) as ex:
            return None, "cannot render %s: %s" % (os.path.relpath(path, work), ex)
    return None, "no cloud yet (neither phenotype/phytomers.ply nor reconstruct/cloud.ply)"


# ------------------------------------------------------------------------------- plots
def strip_plot(title, unit, groups):
    """groups: [(plot, [values])] -> inline SVG strip plot with a median tick per plot."""
    vals = [v for _, vs in groups for v in vs]
    W, H, L, R, T, B = 360, 220, 48, 10, 24, 40
    lo, hi = min(vals), max(vals)
    if hi - lo < 1e-9:
        lo, hi = lo - 1, hi + 1
    pad = (hi - lo) * 0.08
    lo, hi = lo - pad, hi + pad
    ys = lambda v: T + (H - T - B) * (1 - (v - lo) / (hi - lo))
    n = len(groups)
    cw = (W - L - R) / n
    out = ['<svg xmlns="http://www.w3.org/2000/svg" class="plot" width="%d" height="%d" '
           'viewBox="0 0 %d %d" role="img" aria-label="%s">' % (W, H, W, H, e(title)),
           '<text x="%d" y="15" class="t">%s (%s)</text>' % (L, e(title), e(unit)),
           '<line x1="%d" y1="%d" x2="%d" y2="%d" class="ax"/>' % (L, T, L, H - B),
           '<line x1="%d" y1="%d" x2="%d" y2="%d" class="ax"/>' % (L, H - B, W - R, H - B)]
    for k in range(5):
        v = lo + (hi - lo) * k / 4
        out.append('<text x="%d" y="%.1f" class="tk" text-anchor="end">%.3g</text>' % (L - 4, ys(v) + 3, v))
        out.append('<line x1="%d" y1="%.1f" x2="%d" y2="%.1f" class="grid"/>' % (L, ys(v), W - R, ys(v)))
    for i, (plot, vs) in enumerate(groups):
        cx = L + cw * (i + 0.5)
        for j, v in enumerate(vs):
            jit = ((j * 0.618034) % 1 - 0.5) * min(cw * 0.5, 40)  # deterministic jitter
            out.append('<circle cx="%.1f" cy="%.1f" r="3" class="pt"><title>%s: %.4g</title></circle>'
                       % (cx + jit, ys(v), e(plot), v))
        if vs:
            s = sorted(vs)
            med = (s[(len(s) - 1) // 2] + s[len(s) // 2]) / 2
            out.append('<line x1="%.1f" y1="%.1f" x2="%.1f" y2="%.1f" class="med"/>' % (
                cx - min(cw * 0.35, 30), ys(med), cx + min(cw * 0.35, 30), ys(med)))
        label = plot if len(plot) <= 12 else plot[:11] + "\u2026"
        out.append('<text x="%.1f" y="%d" class="tk" text-anchor="middle">%s</text>' % (cx, H - B + 14, e(label)))
        out.append('<text x="%.1f" y="%d" class="tk" text-anchor="middle">n=%d</text>' % (cx, H - B + 27, len(vs)))
    out.append("</svg>")
    return "".join(out)


def trait_plots(tables):
    parts = []
    for table, col, title, unit in TRAITS:
        by_plot = {}
        for r in tables[table]:
            v = num(r.get(col))
            if v is not None:
                by_plot.setdefault(r.get("plot") or "(no plot)", []).append(v)
        if not by_plot:
            parts.append('<div class="plot-empty" data-trait="%s">%s: no values</div>' % (e(col), e(title)))
            continue
        groups = sorted(by_plot.items(), key=lambda kv: natural_key(kv[0]))
        parts.append('<figure data-trait="%s">%s</figure>' % (e(col), strip_plot(title, unit, groups)))
    return "".join(parts)


def natural_key(v):
    import re
    return [(0, int(t), "") if t.isdigit() else (1, 0, t) for t in re.split(r"(\d+)", v or "")]


# ------------------------------------------------------------------------------ report
CSS = """
body{font:14px/1.4 system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:24px;color:#222;background:#fafafa}
h1{font-size:22px;margin:0 0 12px}h2{font-size:17px;margin:28px 0 8px;border-bottom:1px solid #ccc}
table{border-collapse:collapse;background:#fff}td,th{border:1px solid #ccc;padding:3px 8px;text-align:left;vertical-align:top}
th{background:#eee}.summary td:first-child{font-weight:600}
.note{background:#fff8dc;border:1px solid #e0c96b;padding:8px 12px;display:inline-block}
.plots{display:flex;flex-wrap:wrap;gap:12px}.plots figure{margin:0;background:#fff;border:1px solid #ddd}
.plot .t{font-size:12px;font-weight:600}.plot .tk{font-size:10px;fill:#444}
.plot .ax{stroke:#333}.plot .grid{stroke:#eee}.plot .pt{fill:#2a7ab9;fill-opacity:.75}.plot .med{stroke:#d62728;stroke-width:2}
.cards{display:flex;flex-wrap:wrap;gap:12px}.plant{background:#fff;border:1px solid #ddd;padding:8px;width:230px}
.plant img{display:block;margin:0 auto 4px;border:1px solid #eee;image-rendering:pixelated}
.plant h3{font-size:13px;margin:0 0 4px;word-break:break-all}.cap{font-size:11px;color:#666}
.plant table{font-size:12px;width:100%}.fail{color:#b00}.ok{color:#070}
.failures td{font-size:12px;word-break:break-word;max-width:520px}
"""


def build(results, started, finished, plants, phytomers):
    campaign = read_json(os.path.join(results, ".workflow", "campaign.json"), {})
    scans = campaign.get("scans", [])
    status_dir = os.path.join(results, ".workflow", "status")
    failures = read_csv(os.path.join(results, "failures.csv"))
    failed_scans = {r.get("scan", "") for r in failures}
    succeeded = []
    for s in scans:
        if not s.get("chain"):
            continue
        st = read_json(os.path.join(status_dir, "%s.%s.json" % (s["scan_id"], s["chain"][-1])), {})
        if st.get("exit_code") == 0 and s["scan_id"] not in failed_scans:
            succeeded.append(s["scan_id"])
    skipped = [s["scan_id"] for s in scans if not s.get("chain")]
    tables = {"plants": plants, "phytomers": phytomers}

    # plant cards: every runnable scan, plus plants.csv rows for scans not in campaign.json
    by_scan = {r.get("scan_id", ""): r for r in plants}
    cards = []
    for s in scans:
        if s.get("chain"):
            row = by_scan.get(s["scan_id"])
            src = row if row else s  # the table's plot/plant when it has the plant
            cards.append((s["scan_id"], src.get("plot", ""), src.get("plant", ""), row))
    known = {c[0] for c in cards}
    cards += [(r.get("scan_id", ""), r.get("plot", ""), r.get("plant", ""), r) for r in plants
              if r.get("scan_id", "") not in known]
    cards.sort(key=lambda c: (natural_key(c[1]), natural_key(c[2]), c[0]))

    total = (finished - started) if started is not None and finished is not None else None
    h = ['<!DOCTYPE html><html lang="en"><head><meta charset="utf-8">',
         '<meta name="viewport" content="width=device-width, initial-scale=1">',
         '<title>phenopod campaign report</title><style>%s</style></head>' % CSS,
         '<body data-scan-count="%d" data-plant-count="%d" data-failure-count="%d" '
         'data-success-count="%d">' % (len(scans), len(cards), len(failures), len(succeeded)),
         '<h1>phenopod campaign report</h1>',
         '<h2>Summary</h2><table class="summary" id="summary">',
         '<tr><td>Results folder</td><td>%s</td></tr>' % e(results),
         '<tr><td>Scans</td><td id="n-scans">%d</td></tr>' % len(scans),
         '<tr><td>Successes (every stage ok)</td><td id="n-successes">%d</td></tr>' % len(succeeded),
         '<tr><td>Scans with a failed stage</td><td id="n-failed-scans">%d</td></tr>' % len(failed_scans),
         '<tr><td>Failed stages</td><td id="n-failures">%d</td></tr>' % len(failures),
         '<tr><td>Skipped (no stages for the kind yet)</td><td>%d</td></tr>' % len(skipped)]
    if total is not None:
        h.append('<tr><td>Total time</td><td id="total-time">%.1f s (%s to %s UTC)</td></tr>' % (
            total, time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime(started)),
            time.strftime("%H:%M:%S", time.gmtime(finished))))
    h.append('<tr><td>Plants / phytomer rows</td><td>%d / %d</td></tr></table>' % (len(plants), len(phytomers)))

    h.append('<h2>Trait distributions per plot</h2>')
    if not plants and not phytomers:
        h.append('<p class="note" id="no-tables">No phenotype tables yet: plants.csv and '
                 'phytomers.csv have no rows (the segment and phenotype stages are not '
                 'implemented yet, or no scan completed them).</p>')
    else:
        h.append('<div class="plots" id="trait-plots">%s</div>' % trait_plots(tables))

    h.append('<h2>Plants (%d)</h2><div class="cards" id="plants">' % len(cards))
    for sid, plot, plant, row in cards:
        uri, cap = thumbnail(os.path.join(results, "scans", sid))
        h.append('<div class="plant" data-scan="%s"><h3>%s</h3>' % (e(sid), e(sid)))
        h.append('<div class="cap">plot %s, plant %s</div>' % (e(plot or "?"), e(plant or "?")))
        if uri:
            h.append('<img src="%s" width="150" height="200" alt="%s">' % (uri, e(cap)))
        h.append('<div class="cap">%s</div>' % e(cap))
        if row:
            h.append('<table>')
            for col, label, unit in CARD_TRAITS:
                v = row.get(col, "")
                h.append('<tr><td>%s</td><td>%s</td></tr>' % (
                    e(label), e(v + (" " + unit if unit and v else "")) if v else "&ndash;"))
            h.append('</table>')
        elif sid in failed_scans:
            stages = ", ".join(r.get("stage", "") for r in failures if r.get("scan") == sid)
            h.append('<div class="fail">failed: %s</div>' % e(stages))
        else:
            h.append('<div class="cap">no traits yet</div>')
        h.append('</div>')
    h.append('</div>')

    h.append('<h2>Failures (%d)</h2>' % len(failures))
    if failures:
        h.append('<table class="failures" id="failures"><tr>%s</tr>' % "".join(
            "<th>%s</th>" % c for c in ("scan", "stage", "exit code", "first error line", "log")))
        for r in failures:
            h.append('<tr class="failure">%s</tr>' % "".join("<td>%s</td>" % e(r.get(c, "") or "") for c in (
                "scan", "stage", "exit_code", "first_error_line", "log_path")))
        h.append('</table>')
    else:
        h.append('<p id="failures" class="ok">No failed stages.</p>')
    h.append('<p class="cap">Written %s UTC by scripts/workflow/report.py.</p></body></html>\n'
             % time.strftime("%Y-%m-%d %H:%M:%S", time.gmtime()))
    return "".join(h)


def main(argv):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--results", required=True)
    ap.add_argument("--started", type=float)
    ap.add_argument("--finished", type=float)
    ap.add_argument("--plants", help="plants.csv (default RESULTS/plants.csv)")
    ap.add_argument("--phytomers", help="phytomers.csv (default RESULTS/phytomers.csv)")
    ap.add_argument("--out", help="default RESULTS/report.html")
    a = ap.parse_args(argv)
    results = os.path.abspath(a.results)
    plants = read_csv(a.plants or os.path.join(results, "plants.csv"))
    phytomers = read_csv(a.phytomers or os.path.join(results, "phytomers.csv"))
    text = build(results, a.started, a.finished, plants, phytomers)
    out = a.out or os.path.join(results, "report.html")
    tmp = "%s.tmp.%d" % (out, os.getpid())
    with open(tmp, "w", encoding="utf-8") as f:
        f.write(text)
    os.replace(tmp, out)
    print(out)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
