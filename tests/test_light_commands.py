"""The light commands answer at once: they import no heavy library (docs/architecture.md, "Light commands").

Each check runs the commands through ``twoterm_cli.cli.main`` in a fresh
interpreter and reads ``sys.modules`` afterwards; timings are for
benchmarks/light_commands.py, not for a test. Beyond the heavy libraries,
``--version``, ``--help``, ``workcells show`` and ``sql`` import neither numpy
nor pydantic, and a command imports no other command's module (cli/lazy.py,
cli/coercion.py).
"""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import typer.main

from twoterm_cli.cli import app

#: Libraries that cost tenths of a second to seconds to import, or hundreds of MB.
HEAVY = ("scipy", "statsmodels", "pandas", "matplotlib", "robosuite", "mujoco", "torch", "numba", "ray")
DATABASE = ("sqlalchemy", "alembic")
#: A tenth of a second between them, which --version, --help, workcells show and sql do without
#: (numpy: the filter core and the simulation; pydantic: Typer's value conversion, cli/coercion.py).
NUMERIC = ("numpy", "pydantic")

_RUN = r"""
import json, sys
from twoterm_cli.cli import main

report, runs = sys.argv[1], json.loads(sys.argv[2])
codes = []
for args in runs:
    sys.argv = ["twoterm", *args]
    try:
        main()
        codes.append(0)
    except SystemExit as exc:
        codes.append(exc.code or 0)
with open(report, "w") as f:
    json.dump({"codes": codes, "modules": sorted({m.split(".")[0] for m in sys.modules}),
               "twoterm": sorted(m for m in sys.modules if m.startswith("twoterm_cli"))}, f)
"""


def _run(tmp_path: Path, runs: list[list[str]], cwd: Path | None = None, twoterm: bool = False):
    """Run each command line in one fresh interpreter; return the top-level packages it imported and its output.

    ``twoterm``: also return the twoterm_cli modules it imported.
    """
    report = tmp_path / "modules.json"
    r = subprocess.run([sys.executable, "-c", _RUN, str(report), json.dumps(runs)], capture_output=True, text=True,
                       cwd=cwd or tmp_path, env={**__import__("os").environ, "COLUMNS": "100"}, timeout=300)
    assert r.returncode == 0 and report.exists(), r.stdout + r.stderr
    got = json.loads(report.read_text())
    assert got["codes"] == [0] * len(runs), (runs, got["codes"], r.stdout[-2000:], r.stderr[-2000:])
    if twoterm:
        return set(got["modules"]), r.stdout, set(got["twoterm"])
    return set(got["modules"]), r.stdout


def _command_paths() -> list[list[str]]:
    out = []

    def walk(cmd, path):
        out.append(path)
        for name, sub in sorted(getattr(cmd, "commands", {}).items()):
            walk(sub, path + [name])

    walk(typer.main.get_command(app), [])
    return out


def test_version_and_every_help_import_no_heavy_or_database_library(tmp_path):
    paths = _command_paths()
    assert ["frontier"] in paths and ["workcells", "show"] in paths
    runs = [["--version"]] + [p + ["--help"] for p in paths]
    loaded, out = _run(tmp_path, runs)
    assert "twoterm 0.1.0" in out and "frontier" in out
    assert not loaded & set(HEAVY + DATABASE + ("pydantic",)), sorted(loaded & set(HEAVY + DATABASE + ("pydantic",)))


def _command_modules(mods: set[str]) -> set[str]:
    return {m for m in mods if m.startswith("twoterm_cli.cli.")} - {f"twoterm_cli.cli.{m}" for m in ("common", "helptext", "lazy", "coercion", "richhelp")}


def test_version_and_top_level_help_import_no_command_module_nor_numpy(tmp_path):
    loaded, out, mods = _run(tmp_path, [["--version"], ["--help"]], twoterm=True)
    assert "twoterm 0.1.0" in out and "workcells" in out and "Hazard reachability" in out
    assert not loaded & set(HEAVY + DATABASE + NUMERIC), sorted(loaded & set(HEAVY + DATABASE + NUMERIC))
    assert not _command_modules(mods) and "twoterm_cli.filter" not in mods, sorted(mods)


#: What twoterm's help never draws: Markdown help (markdown-it) and Rich tracebacks (Pygments); cli/richhelp.py.
NEVER_DRAWN = ("rich.markdown", "rich.traceback", "rich.syntax", "markdown_it", "pygments")


def _script(tmp_path: Path, code: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, cwd=tmp_path, timeout=300,
                          env={**__import__("os").environ, "COLUMNS": "100"})


def test_version_alone_is_answered_before_typer_and_says_what_the_root_command_says(tmp_path):
    code = ("import sys; sys.argv = ['twoterm', '--version']\nfrom twoterm_cli.__main__ import main\nmain()\n"
            "print(sorted({m.split('.')[0] for m in sys.modules} & {'typer', 'rich', 'click', 'numpy'}), file=sys.stderr)")
    r = _script(tmp_path, code)
    assert r.returncode == 0 and r.stderr.strip() == "[]", r.stderr
    via_root = subprocess.run([sys.executable, "-c", "import sys; sys.argv = ['twoterm', '--version']\n"
                               "from twoterm_cli.cli import main\nmain()"], capture_output=True, text=True, cwd=tmp_path, timeout=300)
    assert via_root.returncode == 0 and r.stdout == via_root.stdout == "twoterm 0.1.0\n", (r.stdout, via_root.stdout)
    # Anything beside --version goes through the command line: its options and errors.
    r = subprocess.run([sys.executable, "-m", "twoterm_cli", "--version", "--nope"], capture_output=True, text=True, cwd=tmp_path,
                       timeout=120)
    assert r.returncode == 2 and "No such option" in r.stderr, r.stderr


def test_help_and_usage_errors_import_neither_markdown_nor_tracebacks(tmp_path):
    runs = [["--help"], ["frontier", "--help"], ["workcells", "show", "--help"], ["sql", "--help"]]
    loaded, out, mods = _run(tmp_path, runs, twoterm=True)
    assert "Hazard reachability" in out and "--margins" in out
    code = ("import sys; sys.argv = ['twoterm', 'frontier', '--margins', 'x']\nfrom twoterm_cli.cli import main\n"
            "try:\n    main()\nexcept SystemExit as e:\n    code = e.code\n"
            "print(code, [m for m in sys.modules if m.split('.')[0] in ('markdown_it', 'pygments') or m in ('rich.markdown', 'rich.traceback')])")
    r = _script(tmp_path, code)
    assert r.stdout.strip() == "2 []" and "margins" in r.stderr, (r.stdout, r.stderr)
    assert not loaded & {"markdown_it", "pygments"}, sorted(loaded & {"markdown_it", "pygments"})
    code = ("import sys, json; sys.argv = ['twoterm', '--help']\nfrom twoterm_cli.cli import main\n"
            "try:\n    main()\nexcept SystemExit:\n    pass\nprint(json.dumps(sorted(sys.modules)), file=sys.stderr)")
    r = _script(tmp_path, code)
    mods = set(__import__("json").loads(r.stderr.strip().splitlines()[-1]))
    assert "typer.rich_utils" in mods and not mods & set(NEVER_DRAWN), sorted(mods & set(NEVER_DRAWN))


def test_the_deferred_rich_classes_are_the_real_ones_when_used(tmp_path):
    code = """
import sys
from twoterm_cli.cli import app, richhelp
import typer.rich_utils as ru
assert "rich.markdown" not in sys.modules and "rich.traceback" not in sys.modules  # nothing drawn yet
import rich.markdown, rich.traceback
assert rich.markdown.Markdown is not ru.Markdown and type(rich.markdown).__name__ == "module"
assert sys.modules["rich.markdown"].__file__.endswith("markdown.py")  # the stand-in module is gone
md = ru.Markdown("*x*", style="bold")
assert type(md) is rich.markdown.Markdown and md.style == "bold"
try:
    raise ValueError("boom")
except ValueError as exc:
    tb = ru.get_traceback(exc, ru.DeveloperExceptionConfig(), [])
assert type(tb) is rich.traceback.Traceback and tb.trace.stacks[0].exc_value == "boom"
assert ru.Traceback.from_exception.__func__ is rich.traceback.Traceback.from_exception.__func__
print("ok")
"""
    r = _script(tmp_path, code)
    assert r.stdout.strip() == "ok", r.stdout + r.stderr


def test_a_typer_that_needs_more_of_the_deferred_modules_gets_the_real_ones(tmp_path):
    # As if a Typer release imported a third name from rich.markdown: the stand-in lacks it, the import
    # fails, and typer.rich_utils is run again with the real modules.
    code = """
import sys
from twoterm_cli.cli import richhelp
richhelp.DEFERRED["rich.markdown"] = ()
richhelp.install()
import typer.rich_utils as ru, rich.markdown
assert ru.Markdown is rich.markdown.Markdown, ru.Markdown
print("ok")
"""
    r = _script(tmp_path, code)
    assert r.stdout.strip() == "ok", r.stdout + r.stderr


@pytest.mark.parametrize("args", [["--help"], ["frontier", "--help"], ["workcells", "show", "--help"], ["sql", "-f", "nope", "x"]])
def test_help_and_errors_are_the_same_with_the_real_rich_modules(tmp_path, args):
    run = ("import sys{pre}; sys.argv = ['twoterm', *sys.argv[1:]]\nfrom twoterm_cli.cli import main\nmain()")
    light = _script(tmp_path, run.format(pre=""), *args)
    real = _script(tmp_path, run.format(pre=", rich.markdown, rich.traceback"), *args)
    assert light.returncode == real.returncode and light.stdout == real.stdout and light.stderr == real.stderr
    assert len(light.stdout + light.stderr) > 50


def test_a_command_imports_only_its_own_module(tmp_path):
    loaded, out, mods = _run(tmp_path, [["sql", "--help"], ["db", "--help"]], twoterm=True)
    assert _command_modules(mods) == {"twoterm_cli.cli.sql", "twoterm_cli.cli.db"}, sorted(mods)
    assert not loaded & set(HEAVY + DATABASE + NUMERIC), sorted(loaded & set(HEAVY + DATABASE + NUMERIC))


def test_a_mistyped_command_is_suggested_without_loading_any(tmp_path):
    r = subprocess.run([sys.executable, "-m", "twoterm_cli", "frontir"], capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "No such command 'frontir'. Did you mean 'frontier'?" in r.stderr, r.stderr


def _render_help(group) -> str:
    import contextlib
    import io

    buf = io.StringIO()
    with group.make_context("twoterm", [], resilient_parsing=True) as ctx, contextlib.redirect_stdout(buf):
        group.format_help(ctx, ctx.make_formatter())
    return buf.getvalue()


def test_each_listed_line_is_the_first_paragraph_of_the_commands_own_help(monkeypatch):
    import inspect

    from twoterm_cli.cli import COMMANDS

    root = typer.main.get_command(app)
    assert list(root.commands) == [e.name for e in COMMANDS]
    for e in COMMANDS:
        cmd = root.commands[e.name]
        assert cmd.name == e.name
        assert inspect.cleandoc(cmd.help or "").split("\n\n")[0] == e.help, (e.name, "update COMMANDS in cli/__init__.py")


@pytest.mark.parametrize("width", ["80", "100"])
def test_top_level_help_is_the_same_with_the_commands_loaded(monkeypatch, width):
    monkeypatch.setenv("COLUMNS", width)
    monkeypatch.delenv("TERMINAL_WIDTH", raising=False)
    lazy = typer.main.get_command(app)
    listed = _render_help(lazy)
    assert lazy.commands.loaded() == []  # listed from the table alone
    loaded = typer.main.get_command(app)
    assert len([loaded.commands[n] for n in loaded.commands]) == len(loaded.commands)
    assert "reach" in listed and listed == _render_help(loaded)


def test_workcells_list_show_and_init_import_no_heavy_library(tmp_path):
    # One workcell per payload kind whose half-extent is computed from its dimensions.
    names = ["frontier_bench", "reach_can_72_119", "reach_bar_50_196", "reach_bowl_50_196_beside"]
    loaded, out = _run(tmp_path, [["workcells"]] + [["workcells", "show", n] for n in names]
                       + [["workcells", "show", "frontier_bench", "--json"], ["workcells", "init", "frontier_bench", "mine.toml"]])
    assert (tmp_path / "mine.toml").exists()
    assert "payload half-extent w" in out and '"payload_half_extent_mm":[18.0,34.1]' in "".join(out.split())
    assert not loaded & set(HEAVY + DATABASE), sorted(loaded & set(HEAVY + DATABASE))


def test_workcells_show_imports_neither_numpy_nor_pydantic(tmp_path):
    # The derived geometry (payload half-extents, span verdicts, layout warnings) is plain arithmetic.
    names = ["frontier_bench", "reach_can_72_119", "reach_bar_50_196", "reach_bowl_50_196_beside", "multi_module"]
    loaded, out, mods = _run(tmp_path, [["workcells", "show", n] for n in names] + [["workcells", "show", "frontier_bench", "--json"]],
                             twoterm=True)
    assert out.count("payload half-extent w") == len(names) and '"payload_half_extent_mm":[18.0,34.1]' in "".join(out.split())
    assert not loaded & set(HEAVY + DATABASE + NUMERIC), sorted(loaded & set(HEAVY + DATABASE + NUMERIC))
    assert "_hashlib" not in loaded  # the workcell digest: CPython's own SHA-256, not OpenSSL's (arms.digest)
    assert _command_modules(mods) == {"twoterm_cli.cli.workcells"}, sorted(mods)


def _adapter_value(annotation, value):
    """Return what Typer's own (Pydantic) conversion makes of ``value``, or the exception it raises."""
    from typer._coercion import build_runtime_param, resolve_type_descriptor
    from typer.models import OptionInfo

    try:
        return build_runtime_param(resolve_type_descriptor(annotation, OptionInfo()))._coerce_value(value, param=None, ctx=None)
    except Exception as exc:
        return exc


def test_values_converted_without_pydantic_are_what_pydantic_makes_of_them():
    from twoterm_cli.cli.coercion import _ASK, plain_value
    from twoterm_cli.cli.sql import Format
    from typer.models import OptionInfo

    texts = ["0", "12", "-3", "-0", "007", "1_0", " 1", "1 ", "+1", "1.5", ".5", "5.", "-0.25", "1e3", "inf", "nan",
             "x", "", "0x10", "１２", "99999999999999999999", "tsv", "CSV", "json", "true", "no"]
    cases = [(a, v) for a in (str, int, float, bool, Format) for v in texts]
    cases += [(int, 3), (int, True), (float, 2.5), (float, 2), (bool, True), (bool, False), (str, b"x"), (Format, Format.csv)]
    plain = 0
    for annotation, value in cases:
        got = plain_value(annotation, OptionInfo(), value)
        if got is _ASK:
            continue  # Typer's adapter converts it (or words the error), as without cli/coercion.py
        plain += 1
        want = _adapter_value(annotation, value)
        assert not isinstance(want, Exception), (annotation, value, got, want)
        assert type(got) is type(want) and repr(got) == repr(want), (annotation, value, got, want)
    # The values a light command meets every time take the plain path.
    assert plain_value(int, OptionInfo(), "12") == 12 and plain_value(float, OptionInfo(), "-0.25") == -0.25
    assert plain_value(Format, OptionInfo(), "tsv") is Format.tsv and plain_value(str, OptionInfo(), "x") == "x"
    assert plain_value(float, OptionInfo(min=0), "1") is _ASK  # a range: Typer's adapter checks it
    assert plain > 40, plain


def test_sql_tells_bad_values_as_typer_does(tmp_path):
    # An unconvertible value goes to Typer's adapter: its message, word for word, and exit 2.
    r = subprocess.run([sys.executable, "-m", "twoterm_cli", "sql", "--db", str(tmp_path / "x.db"), "--timeout", "1_0x", "SELECT 1"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "Invalid value for '--timeout': Input should be a valid number" in r.stderr, r.stderr
    r = subprocess.run([sys.executable, "-m", "twoterm_cli", "sql", "--db", str(tmp_path / "x.db"), "--format", "CSV", "SELECT 1"],
                       capture_output=True, text=True, cwd=tmp_path, timeout=120)
    assert r.returncode == 2 and "'CSV' is not one of 'table', 'csv', 'tsv', 'json'" in r.stderr, r.stderr


def test_sql_on_a_sqlite_file_imports_no_heavy_or_database_library(tmp_path):
    db = tmp_path / "small.db"
    shutil.copy(Path(__file__).parent / "fixtures" / "twoterm_rev0003.db", db)
    loaded, out = _run(tmp_path, [["sql", "--db", str(db), "SELECT count(*) AS n FROM steps"],
                                  ["sql", "--db", str(db), "--format", "tsv", "--timeout", "30", "SELECT seed, success FROM episodes"]])
    assert "n\n20\n" in out and "seed\tsuccess\n" in out
    assert not loaded & set(HEAVY + DATABASE + NUMERIC), sorted(loaded & set(HEAVY + DATABASE + NUMERIC))
    # JSON reads the boolean columns from the ORM models: SQLAlchemy, still no Alembic.
    loaded, out = _run(tmp_path, [["sql", "--db", str(db), "--format", "json", "SELECT success FROM episodes"]])
    assert '"success": true' in out
    assert not loaded & set(HEAVY + ("alembic", "pydantic")), sorted(loaded & set(HEAVY + ("alembic", "pydantic")))


def test_power_imports_only_scipy(tmp_path):
    loaded, out = _run(tmp_path, [["power", "--p-discordant", "0.2", "--difference", "0.1"]])
    assert "matched episodes" in out
    others = set(HEAVY + DATABASE + ("pydantic",)) - {"scipy"}
    assert not loaded & others, sorted(loaded & others)


@pytest.mark.parametrize("name", ["frontier_bench", "reach_can_72_119", "reach_bar_50_196", "reach_bowl_50_196_beside"])
def test_payload_half_extents_from_dimensions_equal_the_built_models(name):
    # workcells show computes these without a simulator; the built model's collision geoms are the reference.
    import numpy as np

    from twoterm_cli.workcells.derived import payload_half_extents
    from twoterm_cli.workcells.env import Workcell
    from twoterm_cli.workcells.spec import load

    spec = load(name)
    wc = Workcell(spec)
    try:
        wc.reset(0, np.random.default_rng(0))
        built = wc.payload_half_extents()
    finally:
        wc.close()
    assert payload_half_extents(spec) == pytest.approx(built, abs=1e-9)


def test_mesh_payloads_have_no_half_extent_without_the_model():
    from twoterm_cli.workcells.derived import payload_half_extents
    from twoterm_cli.workcells.spec import load

    assert payload_half_extents(load("carried_bread")) is None


def test_a_command_registered_on_the_app_instead_of_the_table_is_refused():
    # It would be imported at start-up by every command: the table (COMMANDS) is the one place commands go.
    from twoterm_cli.cli import RootGroup

    t = typer.Typer(cls=RootGroup)
    t.callback()(lambda: None)
    t.command("extra")(lambda: None)
    with pytest.raises(TypeError, match="commands extra are registered on the Typer app"):
        typer.main.get_command(t)
