#!/usr/bin/env python3
"""Checks the relative links of README.md and docs/*.md: every target file must exist in
the repository, and every #anchor must be a heading of the target (GitHub's slugs).

usage: python3 docs/check_links.py   (from anywhere; exit code 1 when a link is broken)
"""
import pathlib
import re
import sys

ROOT = pathlib.Path(__file__).resolve().parent.parent
FILES = [ROOT / "README.md"] + sorted((ROOT / "docs").glob("*.md"))
LINK = re.compile(r"!?\[[^\]]*\]\(([^)\s]+)\)")


def strip_code(text):
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    return re.sub(r"`[^`\n]*`", "", text)


def slugs(path):
    """GitHub's heading anchors of a Markdown file (duplicates get -1, -2, ...)."""
    seen, out = {}, set()
    text = re.sub(r"^```.*?^```", "", path.read_text(encoding="utf-8"), flags=re.S | re.M)
    for m in re.finditer(r"^#{1,6}\s+(.*?)\s*#*\s*$", text, flags=re.M):
        s = m.group(1).strip().lower()
        s = re.sub(r"[^\w\- ]", "", s).replace(" ", "-")
        n = seen.get(s, 0)
        seen[s] = n + 1
        out.add(s if n == 0 else f"{s}-{n}")
    return out


def main():
    bad, count = [], 0
    for f in FILES:
        for target in LINK.findall(strip_code(f.read_text(encoding="utf-8"))):
            if re.match(r"^[a-z]+:", target):
                continue  # http:, https:, mailto:
            count += 1
            path, _, anchor = target.partition("#")
            dest = (f.parent / path).resolve() if path else f
            if not dest.exists():
                bad.append(f"{f.relative_to(ROOT)}: {target}: no such file")
            elif not dest.is_relative_to(ROOT):
                bad.append(f"{f.relative_to(ROOT)}: {target}: outside the repository")
            elif anchor and dest.suffix == ".md" and anchor not in slugs(dest):
                bad.append(f"{f.relative_to(ROOT)}: {target}: no heading #{anchor}")
    for b in bad:
        print(b)
    print(f"{count} relative links in {len(FILES)} files, {len(bad)} broken")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
