"""MISRA C:2012 rule 15.6 inside macro bodies, which clang-tidy's
readability-braces-around-statements does not look into: every if / for / while / else in a
#define has a compound statement as its body. Prints each offence as FILE:LINE and exits 1.

    python tools/check_macro_braces.py FILE...
"""
from __future__ import annotations

import re
import sys

KEYWORD = re.compile(r"\b(if|for|while|else)\b")


def defines(text: str):
    lines = text.split("\n")
    i = 0
    while i < len(lines):
        if re.match(r"\s*#\s*define\b", lines[i]):
            start, body = i + 1, lines[i]
            while body.endswith("\\") and i + 1 < len(lines):
                i += 1
                body = body[:-1] + " " + lines[i]
            yield start, re.sub(r"/\*.*?\*/", " ", body)
        i += 1


def offences(body: str):
    for m in KEYWORD.finditer(body):
        j = m.end()
        if m.group(1) == "else":
            rest = body[j:].lstrip()
            if not (rest.startswith("{") or rest.startswith("if")):
                yield m.group(1)
            continue
        rest = body[j:].lstrip()
        if not rest.startswith("("):
            continue
        depth, k = 0, j + body[j:].index("(")
        while k < len(body):
            depth += {"(": 1, ")": -1}.get(body[k], 0)
            k += 1
            if depth == 0:
                break
        after = body[k:].lstrip()
        # the `while (0)` that closes a do { } while (0)
        if m.group(1) == "while" and body[:m.start()].rstrip().endswith("}"):
            continue
        if not after.startswith("{"):
            yield m.group(1)


def main(paths: list[str]) -> int:
    bad = 0
    for p in paths:
        for line, body in defines(open(p, errors="replace").read()):
            for kw in offences(body):
                print(f"{p}:{line}: '{kw}' in a macro without braces around its body (MISRA C:2012 15.6)")
                bad += 1
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
