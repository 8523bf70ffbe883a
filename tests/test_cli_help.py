"""``cellsheet --version``, ``cellsheet --help`` (every command, an example each, plain text)
and ``cellsheet plugins`` printing whole docstrings."""

from __future__ import annotations

import inspect
from importlib.metadata import version

import pytest

from cellsheet.cli import _parser, main
from cellsheet.hooks import hookspecs
from cellsheet.hooks.manager import available_rules


def commands() -> dict:
    sub = next(a for a in _parser()._actions if a.dest == "command")
    return dict(sub.choices)


def test_version_is_the_package_metadata(capsys):
    with pytest.raises(SystemExit) as info:
        main(["--version"])
    assert info.value.code == 0
    assert capsys.readouterr().out.strip() == f"cellsheet {version('cellsheet')}"


def test_help_names_every_command_with_an_example(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    names = commands()
    assert {"run", "plugins", "check", "ensemble", "figures", "accuracy", "calibrate", "score",
            "scenes"} <= set(names)
    examples = out.split("examples, one per command:", 1)[1]
    starts = [line.split()[:2] for line in examples.splitlines() if line.startswith("  cellsheet")]
    for name in names:
        assert ["cellsheet", name] in starts, name
    assert "``" not in out
    description = out.split("\n\n")[1]  # after the usage line
    assert description.rstrip().endswith(".") and "cellsheet run" not in description


def test_a_command_added_later_appears_in_the_help_by_itself(capsys, monkeypatch):
    import cellsheet.cli as cli

    original = cli._scenes_parser

    def with_one_more(sub):
        original(sub)
        sub.add_parser("frobnicate", help="a command the epilog was not told about")

    monkeypatch.setattr(cli, "_scenes_parser", with_one_more)
    with pytest.raises(SystemExit):
        main(["--help"])
    assert "\n  cellsheet frobnicate --help\n" in capsys.readouterr().out


def test_each_command_help_shows_its_example(capsys):
    with pytest.raises(SystemExit):
        main(["check", "--help"])
    out = capsys.readouterr().out
    assert "example:\n  cellsheet check examples/hexanematic.toml" in out


def flat(text: str) -> str:
    return " ".join(text.replace("``", "").split())


def test_plugins_prints_every_docstring_whole(capsys):
    assert main(["plugins"]) == 0
    out = flat(capsys.readouterr().out)
    docs = [getattr(hookspecs, h).__doc__ for h in vars(hookspecs) if h.startswith("cellsheet_")]
    docs += [cls.__doc__ for cls in available_rules().values() if cls.__doc__]
    assert len(docs) > 20
    for doc in docs:
        assert flat(inspect.cleandoc(doc)) in out, doc
    # the two that used to stop mid-sentence
    assert "after the integrator; they were read by the drifts of this step" in out
    assert "σ_i = σ₀ max(2 - ρ_i/ρ₀, 0), ρ_i = 1/A_i." in out


def test_plugins_lines_are_wrapped(capsys):
    assert main(["plugins"]) == 0
    lines = capsys.readouterr().out.splitlines()
    doc_lines = [l for l in lines if l.startswith("    ") and not l.strip().startswith(
        ("hooks:", "needs:", "reads:")) and " = " not in l]
    assert doc_lines and max(len(l) for l in doc_lines) <= 92
