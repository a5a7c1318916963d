#!/usr/bin/env python3
"""Fails if a module of a planguard crate imports, directly or through others, a module that
imports it back (an import circle between files, issue 14).

Usage: python3 scripts/check_module_cycles.py [CRATES_DIR]   (default: crates)

Reads every `crate::a::b` and `super::a` path outside `#[cfg(test)] mod tests` in each crate's
src/, maps it to the longest module it names, and prints each strongly connected group of more
than one module. A module may use its parent (`crate::report` from `report::grip`): that is how
a parent's shared items reach its children, and it is not counted.
"""
import glob
import os
import re
import sys
from collections import defaultdict


def module_of(src, path):
    parts = os.path.relpath(path, src)[:-3].split("/")
    if parts[-1] in ("mod", "lib"):
        parts = parts[:-1]
    return "::".join(parts)


def graph(src):
    mods = {module_of(src, f): f for f in glob.glob(src + "/**/*.rs", recursive=True)}
    g = defaultdict(set)

    def add(m, cand):
        if cand in mods and cand != m and not m.startswith(cand + "::"):
            g[m].add(cand)

    for m, f in mods.items():
        text = open(f, encoding="utf-8").read()
        cut = text.find("#[cfg(test)]\nmod tests")
        if cut >= 0:
            text = text[:cut]
        for ref in re.findall(r"crate::([a-z_][a-z0-9_]*(?:::[a-z_][a-z0-9_]*)*)", text):
            parts = ref.split("::")
            for n in range(len(parts), 0, -1):
                if "::".join(parts[:n]) in mods:
                    add(m, "::".join(parts[:n]))
                    break
        parent = m.rsplit("::", 1)[0] if "::" in m else ""
        for ref in re.findall(r"\bsuper::([a-z_][a-z0-9_]*)", text):
            add(m, f"{parent}::{ref}" if parent else ref)
        for group in re.findall(r"use crate::\{([^}]*)\}", text, re.S):
            for item in group.split(","):
                add(m, item.strip().split("::")[0])
    return mods, g


def cycles(mods, g):
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in sorted(g[v]):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = []
            while True:
                w = stack.pop()
                on.discard(w)
                comp.append(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(mods):
        if v not in index:
            visit(v)
    return out


def main():
    root = sys.argv[1] if len(sys.argv) > 1 else "crates"
    found = 0
    for src in sorted(glob.glob(os.path.join(root, "*", "src"))):
        for comp in cycles(*graph(src)):
            print(f"{src}: modules import each other: {', '.join(comp)}")
            found += 1
    if found:
        sys.exit(1)
    print(f"no import circles between the modules of {root}/*/src")


if __name__ == "__main__":
    main()
