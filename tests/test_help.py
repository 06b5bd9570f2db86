"""Every command's --help reads well at 80 and 100 columns: placeholders, defaults, choices, nothing cut."""

import re

import pytest
import typer.main
from typer.testing import CliRunner

from twoterm_cli.cli import app
from twoterm_cli.filter import registry


def _commands():
    """Return (path, click command) of every command and group, the root first."""
    out = []

    def walk(cmd, path):
        out.append((path, cmd))
        for name, sub in sorted(getattr(cmd, "commands", {}).items()):
            walk(sub, path + [name])

    walk(typer.main.get_command(app), [])
    return out


COMMANDS = _commands()


def _words(text: str) -> set[str]:
    return set(re.findall(r"[A-Za-z][A-Za-z_]{3,}", text))


@pytest.mark.parametrize("width", [80, 100])
def test_every_help_reads_well(width):
    seen = set()
    for path, cmd in COMMANDS:
        r = CliRunner().invoke(app, path + ["--help"], env={"COLUMNS": str(width), "TERMINAL_WIDTH": None})
        where = "twoterm " + " ".join(path)
        assert r.exit_code == 0, (where, r.output)
        text = r.output
        seen.add(" ".join(path))
        assert all(len(line) <= width for line in text.splitlines()), (where, max(text.splitlines(), key=len))
        for bad in ("<bool>", "<str>", "<int>", "<float>", "<path>", "{"):
            assert bad not in text, (where, bad)
        # A sentence cut by markup or an empty default ("Worker processes .", "URL .").
        assert not re.search(r"\w \.(\s|$)", text), (where, re.search(r".{30}\w \.(\s|$)", text))
        flat = _words(text)
        for p in cmd.params:
            missing = _words(p.help or "") - flat
            assert not missing, (where, p.name, missing)
        for p in cmd.params:
            if getattr(p, "is_flag", False):
                continue
            ann = getattr(getattr(p, "type_descriptor", None), "annotation", None)
            if isinstance(ann, type) and hasattr(ann, "__members__"):
                assert all(m.value in text for m in ann), (where, p.name)
        names = {p.name for p in cmd.params}
        if "workers" in names:
            assert "all cores" in text, where
        if "db" in names:
            assert "./twoterm.db" in text and "TWOTERM_DB" in text, where
        if {"workcell", "policy", "episodes"} <= names:
            assert "frontier_bench" in text and "the workcell's own" in text, where
        if "predicate" in names:
            flat_text = " ".join(text.replace("│", " ").split())
            for name in registry.PREDICATES:
                assert name in flat_text, (where, name)
    assert {"", "frontier", "sql", "episode", "workcells show", "workcells init", "db info"} <= seen


def test_usage_errors_are_one_line_like_every_other_error():
    for args, needle in ((["frontier", "--bogus"], "No such option: --bogus"),
                         (["frontier", "-n", "abc"], "--episodes"),
                         (["sql", "-f", "xml", "SELECT 1"], "'xml' is not one of"),
                         (["nosuch"], "No such command 'nosuch'"),
                         (["episode", "--arm", "1"], "Missing option '--seed'")):
        r = CliRunner().invoke(app, args)
        assert r.exit_code == 2, (args, r.output)
        lines = [ln for ln in r.output.splitlines() if ln.strip()]
        assert len(lines) == 1 and lines[0].startswith("error: ") and needle in lines[0], (args, r.output)
        assert "╭" not in r.output and "Traceback" not in r.output


def test_stored_names_are_accepted_and_inapplicable_options_refused(tmp_path):
    from twoterm_cli.running.experiments import Settings, fallback, frontier

    s = Settings(workcells=("frontier_bench",), episodes=1, workers=1)
    for name in ("conjunctive", "conj", "two_site", "two-site", "composite", "gap_box"):
        assert frontier(s, name, [0.02]).arms[1].predicate == registry.predicate(name).name
    plan = fallback(s, "conjunctive", 0.02, ["barrier_projection", "sampled_search", "search", "barrier", "hold"])
    assert {a.fallback for a in plan.arms if a.fallback} == {"barrier_projection", "sampled_search", "hold"}
    with pytest.raises(Exception, match="--alpha applies to barrier_projection, which the fallbacks run .hold. do not include"):
        fallback(s, "conjunctive", 0.02, ["hold"], alpha=0.9)
    with pytest.raises(Exception, match="--search-to-boundary applies to sampled_search, which the fallbacks run"):
        fallback(s, "conjunctive", 0.02, ["retreat"], search_to_boundary=True)
    assert "conjunctive endpoint" in frontier(s, "composite", [0.02]).notes[0]
    assert frontier(s, "composite", [0.02], [0.005]).notes == ()
    r = CliRunner().invoke(app, ["frontier", "-p", "contact", "--margins", "10", "-n", "1", "--db", str(tmp_path / "x.db")])
    assert r.exit_code == 2 and "takes no margin" in r.output


def test_help_paragraphs_fit_80_columns():
    # Typer keeps a docstring's line breaks after its first paragraph, so a source line longer than the
    # help box wraps into a ragged paragraph at 80 columns (one long line, one short, ...).
    import inspect

    long = []
    for path, cmd in _commands():
        body = inspect.cleandoc(cmd.help or "").split("\n\n", 1)
        for line in (body[1].splitlines() if len(body) > 1 else []):
            if len(line) > 78:
                long.append((" ".join(path) or "twoterm", line))
    assert not long, long
