"""Every command line of the distribution (gpdmp-worker, gpdmp-service, gpdmp-tour): ``--help``
works, every option says what it does, ``--version`` answers on every command and subcommand."""

from __future__ import annotations

import argparse
import sys

import pytest

from gpdmp.service.cli import _parser as service_parser
from gpdmp.service.cli import main as service_main
from gpdmp.service.config import Settings
from gpdmp.tour import main as tour_main
from gpdmp.version import version
from gpdmp.worker.cli import _parser as worker_parser
from gpdmp.worker.cli import main as worker_main
from gpdmp.worker.jobs_cli import WorkerSettings


def _commands(parser: argparse.ArgumentParser, name: str):
    """(name, parser) of ``parser`` and every subcommand below it."""
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _commands(sub, f"{name} {sub_name}")


COMMANDS = dict([*_commands(worker_parser(), "gpdmp-worker"),
                 *_commands(service_parser(), "gpdmp-service")])


def test_every_option_and_argument_has_help():
    missing = [f"{name}: {action.option_strings or action.dest}"
               for name, parser in COMMANDS.items() for action in parser._actions
               if not isinstance(action, argparse._SubParsersAction)
               and not (action.help and action.help.strip())]
    assert missing == []


def test_every_setting_has_a_description():
    for model in (Settings, WorkerSettings):
        assert [n for n, f in model.model_fields.items() if not f.description] == [], model


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_version_on_every_command(name, capsys):
    parser = COMMANDS[name]
    if name == "gpdmp-worker validate":  # its --version is the model version it tests
        assert "model version" in parser._option_string_actions["--version"].help
        return
    main = worker_main if name.startswith("gpdmp-worker") else service_main
    with pytest.raises(SystemExit) as exc:
        main(name.split()[1:] + ["--version"])
    assert exc.value.code == 0
    assert capsys.readouterr().out == f"{name} {version()}\n"
    assert version()[0].isdigit()  # the installed distribution's, not "unknown"


def test_tour_help_and_version(capsys):
    with pytest.raises(SystemExit) as exc:
        tour_main(["--help"])
    assert exc.value.code == 0
    out = capsys.readouterr().out
    assert out.startswith("usage: gpdmp-tour") and "numerical core" in out
    with pytest.raises(SystemExit):
        tour_main(["--version"])
    assert capsys.readouterr().out == f"gpdmp-tour {version()}\n"
    with pytest.raises(SystemExit) as exc:
        tour_main(["--frobnicate"])
    assert exc.value.code == 2


def test_serve_help_lists_every_setting_from_the_model(capsys, monkeypatch):
    monkeypatch.setattr(sys, "argv", ["gpdmp-service"])
    with pytest.raises(SystemExit):
        service_parser().parse_args(["serve", "--help"])
    out = capsys.readouterr().out
    for name, field in Settings.model_fields.items():
        assert f"GPDMP_{name.upper()} (default" in out
        assert field.description is not None
        assert field.description.split()[0] in out


@pytest.mark.slow  # a process of its own
def test_benchmarks_help_and_a_bad_area():
    # benchmarks/ is not part of the package: run it as its README says, from the repo's root
    import subprocess
    from pathlib import Path

    root = Path(__file__).resolve().parents[1]
    run = [sys.executable, "-m", "benchmarks"]
    shown = subprocess.run([*run, "--help"], cwd=root, capture_output=True, text=True)
    assert shown.returncode == 0
    assert all(area in shown.stdout for area in ("core", "availability", "campaigns"))
    bad = subprocess.run([*run, "nope"], cwd=root, capture_output=True, text=True)
    assert bad.returncode == 2 and "unknown benchmark area(s): nope" in bad.stderr
