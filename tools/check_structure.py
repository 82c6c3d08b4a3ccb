#!/usr/bin/env python3
"""Structure rules of ARCHITECTURE.md that the compiler does not check, run by .ci/run:

1. no import circles between the modules of a crate: a module that uses another (`crate::x`,
   `use crate::{x::..}`, `super::` from a child, `child::` from its parent) is not used by it;
2. no function in the driver (`crates/dagmap/src`) is longer than 80 lines: subcommands turn
   flags into library calls, they hold no algorithm.

Exits 1 naming every violation.
"""
import glob
import os
import re
import sys

MAX_DRIVER_FN_LINES = 80


def strip(text):
    i = text.find("#[cfg(test)]")
    if i >= 0:
        text = text[:i]
    return re.sub(r"//[^\n]*", "", text)


def module_cycles(crate_src):
    mods = {}
    for f in glob.glob(crate_src + "/**/*.rs", recursive=True):
        rel = os.path.relpath(f, crate_src)[:-3]
        if rel in ("lib", "main"):
            continue
        if rel.endswith("/mod"):
            rel = rel[:-4]
        mods[rel] = f
    edges = {m: set() for m in mods}
    for m, f in mods.items():
        text = strip(open(f).read())
        refs = set(re.findall(r"crate::([a-z_0-9]+)", text))
        for group in re.findall(r"use crate::\{([^}]*)\}", text, re.S):
            refs |= set(re.findall(r"(?:^|[\s,{])([a-z_0-9]+)::", group))
        if "/" in m and re.search(r"\bsuper::", text):
            refs.add(m.rsplit("/", 1)[0])
        for child in [n for n in mods if n.startswith(m + "/")]:
            if re.search(r"\b" + child.split("/")[-1] + "::", text):
                edges[m].add(child)
        edges[m] |= {r for r in refs if r in mods and r != m}
    # Tarjan's strongly connected components.
    index, low, stack, on, out, counter = {}, {}, [], set(), [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in edges[v]:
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

    for v in sorted(edges):
        if v not in index:
            visit(v)
    return out


def long_functions(paths, limit):
    fn = re.compile(r"^\s*(pub(\([^)]*\))?\s+)?(async\s+)?fn\s+(\w+)")
    found = []
    for f in sorted(paths):
        lines = open(f).read().split("\n")
        for i, line in enumerate(lines):
            m = fn.match(line)
            if not m:
                continue
            depth, started, j = 0, False, i
            while j < len(lines):
                s = re.sub(r'"(\\.|[^"\\])*"', '""', lines[j])
                s = re.sub(r"'(\\.|[^'\\])'", "''", s).split("//")[0]
                for ch in s:
                    if ch == "{":
                        depth, started = depth + 1, True
                    elif ch == "}":
                        depth -= 1
                if (started and depth == 0) or (not started and s.rstrip().endswith(";")):
                    break
                j += 1
            if j - i + 1 > limit:
                found.append(f"{f}:{i + 1}: fn {m.group(4)} is {j - i + 1} lines (at most {limit})")
    return found


def main():
    os.chdir(os.path.join(os.path.dirname(__file__), ".."))
    problems = []
    for src in sorted(glob.glob("crates/*/src")):
        for cycle in module_cycles(src):
            problems.append(f"{src}: modules import each other in a circle: {' <-> '.join(cycle)}")
    driver = glob.glob("crates/dagmap/src/**/*.rs", recursive=True)
    problems += long_functions(driver, MAX_DRIVER_FN_LINES)
    for p in problems:
        print(p)
    crates = len(glob.glob("crates/*/src"))
    print(f"structure: {crates} crates without module circles, driver functions at most {MAX_DRIVER_FN_LINES} lines: {'FAILED' if problems else 'ok'}")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
