"""Run the example commands in the docs and write their real output back into the docs.

    python docs/_examples.py            # run every marked example, rewrite the docs
    python docs/_examples.py --fast     # only the fast ones (those tests/test_docs_examples.py checks)
    python docs/_examples.py --check    # compare instead of writing; exit 1 and show the differences

An example is a ```console block preceded by a marker line:

    <!-- example -->                   fast: run and checked by the test suite
    <!-- example: slow -->             run by this script only (long experiments)
    <!-- example setup="copy tests/fixtures/twoterm_rev0001.db old.db" -->

and a ```bash block preceded by ``<!-- example: setup slow -->`` is run (output
not shown) before the slow examples of its file: it builds their database.
Inside a console block, each ``$ twoterm ...`` line is run in-process (as
``twoterm`` would run it, stdout and stderr together, stdout not a terminal)
in one scratch directory per file, in order, so later examples see what
earlier ones stored; ``$ echo $?`` prints the previous command's exit code.
Fast and slow examples of a file use different databases, so running only
the fast ones gives the same output. Unmarked blocks are illustrations and
are left alone. Output is normalised: trailing spaces dropped, the scratch
directory's path replaced by ``.``, the installed package's by ``<twoterm_cli>``,
the provenance of this machine and checkout (``db info``, ``compare``) by placeholders.
"""

from __future__ import annotations

import argparse
import difflib
import os
import re
import shlex
import shutil
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DOCS = ("docs/commands.md", "docs/report.md", "docs/workcells.md")
#: Tables print at this width, as they do into a pipe or a file.
WIDTH = 200

_MARK = re.compile(r"^<!-- example(?::\s*(?P<kind>[\w ]+))?(?:\s+setup=\"(?P<setup>[^\"]*)\")?\s*-->$")


@dataclass
class Block:
    """One marked code block: where it sits in the file and how it runs."""

    kind: str  # fast | slow | setup
    lang: str
    start: int  # index of the first line inside the fence
    end: int  # index of the closing fence
    setup: str | None


def blocks(lines: list[str]) -> list[Block]:
    """Return the marked blocks of a Markdown file's lines."""
    out = []
    for i, line in enumerate(lines):
        m = _MARK.match(line.strip())
        if not m or i + 1 >= len(lines) or not lines[i + 1].startswith("```"):
            continue
        kind = (m.group("kind") or "fast").strip()
        lang = lines[i + 1][3:].strip()
        end = next(j for j in range(i + 2, len(lines)) if lines[j].startswith("```"))
        out.append(Block("setup" if "setup" in kind else ("slow" if "slow" in kind else "fast"), lang, i + 2, end,
                         m.group("setup")))
    return out


class Runner:
    """Runs example commands in one scratch directory, in process."""

    def __init__(self, workdir: Path):
        from typer.testing import CliRunner

        from twoterm_cli.cli import app, common

        common.out.width = WIDTH  # the same output whether this script runs in a terminal or not
        self.app, self.cli, self.workdir, self.rc = app, CliRunner(), workdir, 0

    def setup(self, text: str) -> None:
        verb, *args = shlex.split(text)
        if verb != "copy" or len(args) != 2:
            raise SystemExit(f"unknown example setup {text!r} (only: copy SRC DST)")
        shutil.copy(ROOT / args[0], self.workdir / args[1])

    def run(self, command: str) -> str:
        argv = shlex.split(command)
        if argv == ["echo", "$?"]:
            return f"{self.rc}\n"
        if not argv or argv[0] != "twoterm":
            raise SystemExit(f"an example runs only twoterm commands (and echo $?), got {command!r}")
        r = self.cli.invoke(self.app, argv[1:], env={"COLUMNS": str(WIDTH), "TWOTERM_DB": None})
        if r.exception is not None and not isinstance(r.exception, SystemExit):
            import traceback

            traceback.print_exception(r.exception)
            raise SystemExit(f"example crashed: $ {command}")
        self.rc = r.exit_code
        return r.output


def _normalise(text: str, workdir: Path) -> list[str]:
    import twoterm_cli

    # Where the package is installed differs between an editable checkout and site-packages.
    package = str(Path(twoterm_cli.__file__).resolve().parent)
    text = text.replace(package, "<twoterm_cli>")
    text = text.replace(str(workdir) + "/", "").replace(str(workdir), ".")
    # Provenance (db info, compare) names this machine and checkout: keep its shape, not its values.
    text = re.sub(r"(runs [0-9, -]+: twoterm \S+) \(.*$", r"\1 (<commit>), <Python, numpy, mujoco, robosuite, torch, numba; CPU; BLAS; OS>",
                  text, flags=re.M)
    text = re.sub(r"^(\s*)commit \S+; CPU flags: .*?; numpy SIMD: .*?; LIBERO: .*?; (executor .*)$",
                  r"\1commit <sha>; CPU flags: <...>; numpy SIMD: <...>; LIBERO: <...>; \2", text, flags=re.M)
    text = re.sub(r"(; executor \S+), \d+ workers$", r"\1, <cores> workers", text, flags=re.M)  # the default -j is the cores
    lines = [ln.rstrip() for ln in text.splitlines()]
    while lines and not lines[-1]:
        lines.pop()
    return lines


def _console(runner: Runner, body: list[str], workdir: Path) -> list[str]:
    out = []
    for line in body:
        if line.startswith("$ "):
            out.append(line.rstrip())
            out += _normalise(runner.run(line[2:].strip()), workdir)
    return out


def process(path: Path, fast_only: bool) -> tuple[list[str], list[str]]:
    """Return (the file's lines now, its lines with every run example's output regenerated)."""
    lines = path.read_text(encoding="utf-8").splitlines()
    new = list(lines)
    marked = blocks(lines)
    if not marked:
        return lines, new
    old_cwd = os.getcwd()
    with tempfile.TemporaryDirectory(prefix="twoterm-docs-") as tmp:
        workdir = Path(tmp).resolve()
        os.chdir(workdir)
        try:
            runner = Runner(workdir)
            # Later blocks first in the replacement, so earlier line numbers stay valid.
            replaced: list[tuple[Block, list[str]]] = []
            for kind in (("fast",) if fast_only else ("fast", "setup", "slow")):
                for b in (b for b in marked if b.kind == kind):
                    if b.setup:
                        runner.setup(b.setup)
                    body = lines[b.start:b.end]
                    if b.kind == "setup":
                        for cmd in (ln.split("#", 1)[0].strip() for ln in body):
                            if cmd:
                                text = runner.run(cmd)
                                if runner.rc != 0:
                                    raise SystemExit(f"{path.name}: setup command failed: {cmd}\n{text}")
                        continue
                    replaced.append((b, _console(runner, body, workdir)))
            for b, body in sorted(replaced, key=lambda x: -x[0].start):
                new[b.start:b.end] = body
        finally:
            os.chdir(old_cwd)
    return lines, new


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--fast", action="store_true", help="only the fast examples (the ones the tests check)")
    ap.add_argument("--check", action="store_true", help="compare, do not write; exit 1 on a difference")
    ap.add_argument("files", nargs="*", default=list(DOCS))
    args = ap.parse_args(argv)
    differ = False
    for f in args.files:
        path = ROOT / f
        old, new = process(path, args.fast)
        if old == new:
            print(f"{f}: up to date")
            continue
        differ = True
        if args.check:
            sys.stdout.writelines(difflib.unified_diff([x + "\n" for x in old], [x + "\n" for x in new], f, f + " (now)"))
        else:
            path.write_text("\n".join(new) + "\n", encoding="utf-8")
            print(f"{f}: rewritten")
    return 1 if differ and args.check else 0


if __name__ == "__main__":
    sys.path.insert(0, str(ROOT))
    raise SystemExit(main())
