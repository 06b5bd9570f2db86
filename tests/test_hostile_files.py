"""Files a user hands twoterm are accepted or refused in one line per problem naming the file (issue 28, items 3 and 5).

Workcell files, study protocols and BC checkpoints, deeply nested and then
mutated at random (Hypothesis), each through the command a user would run:
success, or exit 2 and one ``error:`` line naming the file (and the field
where there is one); never a traceback, never a database file.

The suite runs a bounded number of examples (see ``PROFILE`` below);
``pytest tests/test_hostile_files.py --hypothesis-profile=battery`` runs the
larger battery (docs/guarantees.md gives both counts).
"""

import json
import math
import re
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st
from typer.testing import CliRunner

from twoterm_cli._resources import protocols_dir, workcells_dir
from twoterm_cli.cli import app
from twoterm_cli.policies.bc import content_hash, save_checkpoint, shipped_checkpoint

from _procs import child_env

# The suite's example counts; `--hypothesis-profile=battery` (registered in conftest.py: 2000 per property) overrides them.
PROFILE = dict(deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
#: Examples per property in the suite; the battery profile's max_examples overrides it.
SUITE_EXAMPLES = 25


def _examples(n: int = SUITE_EXAMPLES) -> int:
    chosen = settings.default.max_examples  # the loaded profile's (100 unless --hypothesis-profile says otherwise)
    return chosen if chosen >= 1000 else n


def _cli(*args):
    r = CliRunner().invoke(app, [str(a) for a in args])
    return r.exit_code, r.output, r.exception


def _refused_or_ok(code, output, exc, *needles):
    """Success, or exit 2 and one line per problem, each starting 'error:', holding the needles; never an exception of twoterm's.

    A file with several problems prints each on its own line (issue 26: "one problem per line").
    """
    assert code in (0, 2), (code, output, repr(exc))
    assert isinstance(exc, (SystemExit, type(None))), (output, repr(exc))
    assert "Traceback" not in output
    if code == 2:
        lines = [x for x in output.splitlines() if x.strip()]
        assert lines and all(x.startswith("error: ") for x in lines), output
        for n in needles:
            assert n in output, (n, output)


def _deep(depth: int, opener="[", closer="]") -> str:
    return opener * depth + closer * depth


# -- item 3: deeply nested files ------------------------------------------------------------------

BENCH = (workcells_dir() / "frontier_bench.toml").read_text()
PAPER = (protocols_dir() / "paper.toml").read_text()

NESTS = {
    "list-5000": _deep(5000),
    "list-500": _deep(500),
    "list-20": _deep(20),  # parses; deeper than any field may nest
    "table-3000": "{a = " * 3000 + "1" + "}" * 3000,
}


@pytest.mark.parametrize("nest", list(NESTS))
@pytest.mark.parametrize("kind", ["workcell", "study"])
def test_deeply_nested_file_is_one_line_naming_file_and_field(tmp_path, kind, nest):
    f = tmp_path / f"deep_{kind}.toml"
    body = BENCH.replace('name = "frontier_bench"', 'name = "deep_bench"') if kind == "workcell" else PAPER
    # A new top-level key before the first table, so that it is a field of the file itself.
    head, sep, rest = body.partition("\n[")
    f.write_text(f"{head}\nx = {NESTS[nest]}\n{sep.lstrip(chr(10))}{rest}" if sep else f"{body}\nx = {NESTS[nest]}\n")
    db = tmp_path / "never.db"
    for args in ((["workcells", "show", f], ["frontier", "-w", f, "--episodes", 1, "--quiet", "--db", db])
                 if kind == "workcell" else
                 (["study", f, "--dry-run", "--no-estimate", "--db", db], ["study", f, "--quiet", "--db", db])):
        code, out, exc = _cli(*args)
        assert code == 2, (out, exc)
        _refused_or_ok(code, out, exc, str(f), "'x'" if nest != "list-20" else "x")
    assert not db.exists()


def test_deeply_nested_study_file_through_the_real_command(tmp_path):
    f = tmp_path / "deep.toml"
    f.write_text('name = "x"\nx = ' + _deep(5000) + "\n")
    r = subprocess.run([sys.executable, "-m", "twoterm_cli", "study", str(f), "--db", str(tmp_path / "n.db")],
                       capture_output=True, text=True, env=child_env(), timeout=300)
    assert r.returncode == 2 and r.stderr.startswith(f"error: {f}: ") and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not (tmp_path / "n.db").exists()


def _ckpt_arrays() -> dict:
    with np.load(shipped_checkpoint()) as z:
        return {k: z[k] for k in z.files if k != "content_hash"}


def test_deeply_nested_checkpoint_meta_is_one_line(tmp_path):
    a = _ckpt_arrays()
    a["meta"] = np.array(_deep(100_000))
    f = tmp_path / "deep.npz"
    save_checkpoint(f, a)  # a valid content hash: the file gets as far as reading its meta record
    db = tmp_path / "never.db"
    for args in (["policy", "show", f], ["frontier", "--policy", f"bc:{f}", "--episodes", 1, "--quiet", "--db", db]):
        code, out, exc = _cli(*args)
        assert code == 2
        _refused_or_ok(code, out, exc, str(f), "meta")
    assert not db.exists()


# -- item 5: the hostile-input battery --------------------------------------------------------------

# Values a field should never hold, and some it may.
HOSTILE = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e-320, -1.0, 0, -0, 2**63, -(2**63), 2**64, 10**30, True,
                     False, "", " ", "\x00", "\x1b[31m", "[/x]", "名字", "a\nb", "\u202e", "🦾" * 50, [], {}, [[]], [1, "a"],
                     {"a": 1}]),
    st.integers(), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=40),
    st.lists(st.floats(allow_nan=True), max_size=5), st.dictionaries(st.text(max_size=8), st.integers(), max_size=3),
)


def _toml_value(v) -> str:
    """Write ``v`` as TOML (tomllib reads nan/inf; strings escaped as JSON strings are valid TOML basic strings)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, int):
        return str(v)
    if isinstance(v, str):
        return json.dumps(v)
    if isinstance(v, list):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(str(k))} = {_toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


_ASSIGN = re.compile(r"^(\s*)([A-Za-z_][A-Za-z0-9_]*)(\s*=\s*)(.+)$")


def _assignments(text: str) -> list[int]:
    return [i for i, line in enumerate(text.splitlines()) if _ASSIGN.match(line) and not line.lstrip().startswith("#")]


@st.composite
def mutated_toml(draw, text: str):
    """``text`` with one to three mutations: a field's value replaced, a field dropped, an unknown field, a duplicate,
    truncation, random bytes spliced in, or deep nesting."""
    lines = text.splitlines()
    for _ in range(draw(st.integers(1, 3))):
        spots = _assignments("\n".join(lines))
        op = draw(st.sampled_from(["value", "value", "value", "drop", "unknown", "duplicate", "truncate", "bytes", "nest"]))
        if op in ("value", "drop", "duplicate", "nest") and spots:
            i = draw(st.sampled_from(spots))
            m = _ASSIGN.match(lines[i])
            if op == "value":
                lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{_toml_value(draw(HOSTILE))}"
            elif op == "drop":
                del lines[i]
            elif op == "duplicate":
                lines.insert(i, lines[i])
            else:
                d = draw(st.sampled_from([3, 17, 40, 2000]))
                lines[i] = f"{m.group(1)}{m.group(2)}{m.group(3)}{_deep(d)}"
        elif op == "unknown":
            key = draw(st.sampled_from(["marginz", "x", "name2", "ÿ", "modul"]))
            lines.insert(draw(st.integers(0, len(lines))), f"{key} = {_toml_value(draw(HOSTILE))}")
        elif op == "truncate":
            joined = "\n".join(lines)
            lines = joined[: draw(st.integers(0, len(joined)))].splitlines()
        elif op == "bytes":
            joined = "\n".join(lines)
            at = draw(st.integers(0, len(joined)))
            junk = draw(st.binary(min_size=1, max_size=16)).decode("latin-1")
            lines = (joined[:at] + junk + joined[at:]).splitlines()
    return "\n".join(lines) + "\n"


def _write(path: Path, text: str) -> None:
    # latin-1 round-trips the spliced bytes; valid text stays UTF-8 where it was ASCII.
    try:
        path.write_text(text, encoding="utf-8")
    except UnicodeEncodeError:
        path.write_bytes(text.encode("utf-8", "surrogatepass"))


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    return tmp_path_factory.mktemp("battery")


WORKCELLS = sorted(p.name for p in workcells_dir().glob("*.toml"))


@settings(max_examples=_examples(), **PROFILE)
@given(data=st.data())
def test_mutated_workcell_files(work, data):
    name = data.draw(st.sampled_from(WORKCELLS))
    text = data.draw(mutated_toml((workcells_dir() / name).read_text()))
    f = work / "wc.toml"
    _write(f, text)
    code, out, exc = _cli("workcells", "show", f)
    _refused_or_ok(code, out, exc, str(f))


@settings(max_examples=_examples(), **PROFILE)
@given(data=st.data())
def test_mutated_study_protocols(work, data):
    text = data.draw(mutated_toml(PAPER))
    f = work / "study.toml"
    _write(f, text)
    db = work / "never.db"
    code, out, exc = _cli("study", f, "--dry-run", "--no-estimate", "--db", db)
    _refused_or_ok(code, out, exc, str(f))
    assert not db.exists()


@st.composite
def mutated_checkpoint(draw):
    """The shipped checkpoint's arrays and meta, mutated; the content hash recomputed (else every edit stops there)
    unless the mutation is to the file's bytes themselves."""
    a = _ckpt_arrays()
    meta = json.loads(str(a["meta"]))
    op = draw(st.sampled_from(["meta", "meta", "meta", "drop_meta", "array", "drop_array", "extra_array", "dtype", "bytes",
                               "truncate"]))
    raw = None
    if op == "meta":
        key = draw(st.sampled_from(sorted(meta) + ["train.seed", "train.epochs", "unknown"]))
        value = draw(HOSTILE)
        if key.startswith("train."):
            meta["train"][key.split(".")[1]] = value
        else:
            meta[key] = value
    elif op == "drop_meta":
        del meta[draw(st.sampled_from(sorted(meta)))]
    elif op == "array":
        k = draw(st.sampled_from(sorted(a)))
        if k != "meta":
            shape = draw(st.sampled_from([(), (0,), (3,), (23,), (2, 2), a[k].shape]))
            fill = draw(st.sampled_from([math.nan, math.inf, 0.0, -1.0, 1e308]))
            a[k] = np.full(shape, fill)
    elif op == "drop_array":
        del a[draw(st.sampled_from(sorted(a)))]
    elif op == "extra_array":
        a[draw(st.sampled_from(["w9", "b3", "zz"]))] = np.zeros(3)
    elif op == "dtype":
        k = draw(st.sampled_from(sorted(k for k in a if k != "meta")))
        a[k] = a[k].astype(draw(st.sampled_from([np.int8, np.complex64, np.bool_, "U3"])))
    if "meta" in a:
        try:
            a["meta"] = np.array(json.dumps(meta, allow_nan=True))
        except (TypeError, ValueError):
            a["meta"] = np.array("{}")
    if op in ("bytes", "truncate"):
        import io

        buf = io.BytesIO()
        np.savez(buf, **a, content_hash=np.array(content_hash(a)))
        raw = bytearray(buf.getvalue())
        if op == "truncate":
            raw = raw[: draw(st.integers(0, len(raw) - 1))]
        else:
            for _ in range(draw(st.integers(1, 8))):
                raw[draw(st.integers(0, len(raw) - 1))] = draw(st.integers(0, 255))
    return a, (bytes(raw) if raw is not None else None)


@settings(max_examples=_examples(), **PROFILE)
@given(ck=mutated_checkpoint())
def test_mutated_checkpoints(work, ck):
    arrays, raw = ck
    f = work / "bc.npz"
    if raw is not None:
        f.write_bytes(raw)
    else:
        save_checkpoint(f, arrays)
    code, out, exc = _cli("policy", "show", f)
    _refused_or_ok(code, out, exc, str(f))


@settings(max_examples=_examples(40), **PROFILE)
@given(raw=st.binary(max_size=4096))
def test_random_bytes_as_any_file(work, raw):
    db = work / "never.db"
    for suffix, args in ((".toml", ["workcells", "show"]), (".toml", ["study"]), (".npz", ["policy", "show"])):
        f = work / f"random{suffix}"
        f.write_bytes(raw)
        extra = ["--dry-run", "--no-estimate", "--db", db] if args == ["study"] else []
        code, out, exc = _cli(*args, f, *extra)
        _refused_or_ok(code, out, exc, str(f))
    assert not db.exists()


#: Study files the battery found a traceback for (each a TypeError before the fix), kept as fixed cases.
FOUND = [
    ('name = "reach"', "name = [[[]]]", "experiment[0].name"),
    ('workcells = ["frontier_bench"]', "workcells = nan", "workcells: invalid value nan"),
]


@pytest.mark.parametrize("old,new,needle", FOUND, ids=[n for _, n, _ in FOUND])
def test_study_files_the_battery_found(tmp_path, old, new, needle):
    f = tmp_path / "found.toml"
    f.write_text(PAPER.replace(old, new, 1))
    code, out, exc = _cli("study", f, "--dry-run", "--no-estimate", "--db", tmp_path / "never.db")
    assert code == 2
    _refused_or_ok(code, out, exc, str(f), needle)
    assert not (tmp_path / "never.db").exists()


@pytest.mark.parametrize("name,dtype", [("obs_std", "U3"), ("w0", "U3"), ("act_std", np.complex64), ("demo_seeds", np.bool_)])
def test_checkpoint_arrays_of_the_wrong_kind_the_battery_found(tmp_path, name, dtype):
    # A string normalisation scale was a numpy UFuncTypeError before the fix.
    a = _ckpt_arrays()
    a[name] = a[name].astype(dtype)
    f = tmp_path / "kind.npz"
    save_checkpoint(f, a)
    code, out, exc = _cli("policy", "show", f)
    assert code == 2
    _refused_or_ok(code, out, exc, str(f), name)


def test_a_few_hostile_files_through_the_real_commands(tmp_path):
    """The same promise through the installed entry point (subprocesses), for one file of each kind."""
    bad_wc = tmp_path / "wc.toml"
    bad_wc.write_text(BENCH.replace("max_steps = 300", "max_steps = nan"))
    bad_study = tmp_path / "s.toml"
    bad_study.write_text(PAPER.replace("episodes = 192", 'episodes = "\x1b[31m"'))
    bad_ck = tmp_path / "c.npz"
    with zipfile.ZipFile(bad_ck, "w") as z:
        z.writestr("meta.npy", b"\x93NUMPY garbage")
    db = tmp_path / "never.db"
    for args in (["frontier", "-w", bad_wc, "--episodes", 1, "--db", db], ["study", bad_study, "--db", db],
                 ["frontier", "--policy", f"bc:{bad_ck}", "--episodes", 1, "--db", db]):
        r = subprocess.run([sys.executable, "-m", "twoterm_cli", *map(str, args)], capture_output=True, text=True,
                           env=child_env(), timeout=300)
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and r.stderr.startswith("error: ") and "Traceback" not in r.stderr
    assert not db.exists()
