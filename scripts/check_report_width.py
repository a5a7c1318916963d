#!/usr/bin/env python3
"""Checks that a planguard report fits a 1280-px window: no horizontal scrolling (stdlib only).

usage:   python3 scripts/check_report_width.py REPORT_DIR [WIDTH]
example: planguard report --results results.json --out /tmp/r
         python3 scripts/check_report_width.py /tmp/r
         python3 scripts/check_report_width.py /tmp/r 1024

Loads REPORT_DIR/index.html in headless Chromium at WIDTH (default 1280) px and measures, after
layout, in the browser itself:
  - the page: document.documentElement.scrollWidth must not exceed the window's width;
  - every table's and code block's scroll box (the report wraps tables in a `.tablewrap` with
    `overflow-x:auto`, so a too-wide table scrolls inside its box instead of widening the page):
    its scrollWidth must not exceed its clientWidth (1 px of rounding allowed). Folded
    <details> are opened first, so the tables inside them are measured too.
The measurement runs as a small script appended to a temporary copy of the page; it writes its
findings as JSON into the DOM, which Chromium prints with --dump-dom. The report itself holds
no script and is not modified. Exit 0 with one summary line when everything fits; exit 1
listing each box that overflows (its heading, its width and the width available); exit 2 on
usage errors or when no Chromium is found (apt-get install -y chromium).
"""

import json
import os
import re
import shutil
import subprocess
import sys
import tempfile

MARK = "pg-width-check"

# Runs at the end of <body> (layout of the text and tables is complete there; the figures are
# <img> with max-width:100% and cannot widen the page), and again on load to be sure.
PROBE = """
<script>
(function () {
  function heading(el) {
    for (var n = el; n; n = n.previousElementSibling || n.parentElement) {
      if (/^H[1-3]$/.test(n.tagName)) return n.textContent;
    }
    return "(top)";
  }
  function measure() {
    // Folded tables count too: open every <details> before measuring.
    var folds = document.querySelectorAll("details");
    for (var k = 0; k < folds.length; k++) folds[k].open = true;
    var out = {window: window.innerWidth, page: document.documentElement.scrollWidth,
               boxes: 0, over: []};
    var boxes = document.querySelectorAll(".tablewrap, pre, table");
    for (var i = 0; i < boxes.length; i++) {
      var b = boxes[i];
      if (b.id === "%(mark)s") continue;
      // A table in a scroll box is measured by its box.
      if (b.tagName === "TABLE" && b.parentElement.classList.contains("tablewrap")) continue;
      out.boxes++;
      var limit = b.tagName === "TABLE" ? b.parentElement.clientWidth : b.clientWidth;
      if (b.scrollWidth > limit + 1) {
        out.over.push({kind: b.tagName.toLowerCase() + (b.className ? "." + b.className : ""),
                       heading: heading(b), width: b.scrollWidth, available: limit});
      }
    }
    var el = document.getElementById("%(mark)s");
    if (!el) { el = document.createElement("pre"); el.id = "%(mark)s"; el.hidden = true;
               document.body.appendChild(el); }
    el.textContent = JSON.stringify(out);
  }
  measure();
  window.addEventListener("load", measure);
})();
</script>
""" % {"mark": MARK}


def usage(code):
    print(__doc__.strip(), file=sys.stderr if code else sys.stdout)
    sys.exit(code)


def browser():
    for b in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(b)
        if path:
            return path
    print("error: no chromium found (apt-get install -y chromium)", file=sys.stderr)
    sys.exit(2)


def measure(html_path, width):
    """Returns the probe's findings for html_path at the given window width."""
    try:
        html = open(html_path, encoding="utf-8").read()
    except OSError as e:
        print(f"error: {html_path}: {e.strerror}", file=sys.stderr)
        sys.exit(1)
    if "</body>" not in html:
        print(f"error: {html_path}: no </body>: not a planguard report page", file=sys.stderr)
        sys.exit(1)
    with tempfile.TemporaryDirectory() as tmp:
        probe = os.path.join(tmp, "index.html")
        with open(probe, "w", encoding="utf-8") as f:
            f.write(html.replace("</body>", PROBE + "</body>", 1))
        cmd = [browser(), "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic",
               "--no-first-run", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--hide-scrollbars", f"--user-data-dir={tmp}/profile",
               f"--window-size={width},1000", "--virtual-time-budget=5000", "--dump-dom",
               "file://" + probe]
        try:
            dom = subprocess.run(cmd, capture_output=True, text=True, timeout=120).stdout
        except subprocess.TimeoutExpired:
            print(f"error: chromium did not finish loading {html_path} in 120 s", file=sys.stderr)
            sys.exit(1)
    m = re.search(r'<pre id="%s"[^>]*>(.*?)</pre>' % MARK, dom, re.S)
    if not m:
        print(f"error: chromium printed no measurement for {html_path} (did the page load?)",
              file=sys.stderr)
        sys.exit(1)
    text = m.group(1).replace("&quot;", '"').replace("&lt;", "<").replace("&gt;", ">")
    return json.loads(text.replace("&amp;", "&"))


def main():
    args = sys.argv[1:]
    if not args or args[0] in ("-h", "--help"):
        usage(0 if args else 2)
    try:
        width = int(args[1]) if len(args) > 1 else 1280
    except ValueError:
        print(f"error: WIDTH must be a whole number of pixels, got {args[1]!r}", file=sys.stderr)
        sys.exit(2)
    html = os.path.join(args[0], "index.html")
    r = measure(html, width)
    problems = []
    if r["window"] != width:
        problems.append(f"the window is {r['window']} px wide, not {width}: measurement invalid")
    if r["page"] > r["window"]:
        problems.append(f"the page is {r['page']} px wide in a {r['window']}-px window")
    for o in r["over"]:
        problems.append(f"{o['kind']} under \"{o['heading']}\" is {o['width']} px wide, "
                        f"{o['available']} px available")
    if problems:
        for p in problems:
            print(f"error: {html}: {p}", file=sys.stderr)
        sys.exit(1)
    print(f"{html}: page {r['page']} px, {r['boxes']} tables and code blocks, "
          f"all fit a {width}-px window")


if __name__ == "__main__":
    main()
