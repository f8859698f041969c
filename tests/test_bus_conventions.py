"""The bus chosen as python-can's own tools choose it (issue 20): `-i/-c/-b`, or one `--bus`
string; with neither, python-can's configuration (`can.util.load_config`: CAN_INTERFACE...,
~/.canrc); else `virtual`, which a node command says no other process can reach. No bitrate
is forced on an adapter. Each through the command a user runs, `--check` (nothing opened)."""

from __future__ import annotations

import pytest

from lvvactl.cli import main

CAN_VARS = ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG")


@pytest.fixture(autouse=True)
def _no_config(monkeypatch, tmp_path):
    """No python-can configuration but the one a test writes (HOME is a fresh folder)."""
    for k in CAN_VARS:
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))


def _run(capsys, argv: list[str]) -> tuple[int, str]:
    """The exit status and stderr of `lvvactl ARGV` (argparse's own errors exit as SystemExit)."""
    try:
        code = main(argv)
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err


def test_no_bus_given_and_none_configured_is_virtual_and_says_no_process_reaches_it(capsys):
    code, err = _run(capsys, ["plant", "--check"])
    assert code == 0
    assert "on virtual:lvva" in err
    note = [line for line in err.splitlines() if "no other process" in line]
    assert len(note) == 1 and "-i udp_multicast" in note[0]


def test_python_cans_environment_names_the_bus(capsys, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("CAN_CHANNEL", "239.74.163.9")
    code, err = _run(capsys, ["controller", "--check"])
    assert code == 0, err
    assert "udp_multicast:239.74.163.9 from python-can's configuration" in err
    assert "no other process" not in err


def test_a_python_can_config_file_names_the_bus(capsys, tmp_path):
    (tmp_path / ".canrc").write_text("[default]\ninterface = udp_multicast\n"
                                     "channel = 239.74.163.8\n")
    code, err = _run(capsys, ["record", str(tmp_path / "bus.log"), "--check"])
    assert code == 0, err
    assert "udp_multicast:239.74.163.8" in err


def test_a_configured_bitrate_a_software_bus_cannot_take_is_said_left_out(capsys, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "udp_multicast")
    monkeypatch.setenv("CAN_BITRATE", "500000")
    code, err = _run(capsys, ["sequence", "--check"])
    assert code == 0, err
    assert "bitrate left out" in err


def test_flags_win_over_the_configuration(capsys, monkeypatch):
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    code, err = _run(capsys, ["plant", "-i", "udp_multicast", "-c", "239.1.2.3", "--check"])
    assert code == 0, err
    assert "on udp_multicast:239.1.2.3" in err and "configuration" not in err


def test_an_adapters_bitrate_is_the_users(capsys, tmp_path):
    code, err = _run(capsys, ["record", str(tmp_path / "x.log"), "-i", "pcan", "-c",
                              "PCAN_USBBUS1", "-b", "250000", "--check"])
    assert code == 0, err
    assert "pcan:PCAN_USBBUS1,bitrate=250000" in err
    from lvvactl.hil.bus import BusSettings

    assert "bitrate" not in BusSettings.of("pcan", "PCAN_USBBUS1").bus_kwargs()


@pytest.mark.parametrize(("argv", "env", "says"), [
    (["-i", "virtual", "-b", "500000"], {}, "virtual has no option 'bitrate'"),
    (["--bus", "virtual", "-i", "udp_multicast"], {}, "not both"),
    (["-c", "vcan0"], {}, "no interface to go with them"),
    (["-b", "2000000"], {}, "outside"),
    ([], {"CAN_INTERFACE": "nope"}, 'Unknown interface type "nope"'),
    ([], {"CAN_INTERFACE": "udp_multicast", "CAN_CHANNEL": "10.0.0.1"},
     "not a multicast group"),
])
def test_a_contradiction_or_a_bad_configuration_is_one_line_and_exit_2(capsys, monkeypatch,
                                                                      argv, env, says):
    for k, v in env.items():
        monkeypatch.setenv(k, v)
    code, err = _run(capsys, ["plant", *argv, "--check"])
    assert code == 2
    lines = [line for line in err.splitlines() if line.strip()]
    assert len(lines) == 1 and says in lines[0], err



def test_three_processes_meet_on_the_bus_python_cans_conventions_name(tmp_path):
    """The LEG in lockstep across real processes, each given its bus another way: the
    controller by python-can's environment, the sequencer by -i/-c, the plant by a python-can
    config file in its HOME; the plant's run ends (exit 0) with every tick exchanged."""
    import json
    import os
    import subprocess
    import sys

    from support import need_multicast

    group = "239.74.163.11"
    need_multicast(group)
    home = tmp_path / "home"
    home.mkdir()
    (home / ".canrc").write_text(f"[default]\ninterface = udp_multicast\nchannel = {group}\n")
    base = {k: v for k, v in os.environ.items() if k not in CAN_VARS}

    def spawn(args: list[str], **env: str) -> subprocess.Popen:
        return subprocess.Popen([sys.executable, "-m", "lvvactl.cli", *args,
                                 "--scenario", "exhaust-1khz"], cwd=tmp_path,
                                env={**base, **env}, stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)

    ctrl = spawn(["controller"], CAN_INTERFACE="udp_multicast", CAN_CHANNEL=group)
    seq = spawn(["sequence", "-i", "udp_multicast", "-c", group])
    plant = spawn(["plant", "--duration", "0.1", "--json"], HOME=str(home))
    out, err = plant.communicate(timeout=300)
    for p in (ctrl, seq):
        p.wait(timeout=30)
    assert plant.returncode == 0, err
    assert f"udp_multicast:{group} from python-can's configuration" in err
    summary = json.loads(out)
    assert summary["ticks"] == 100
    assert ctrl.returncode == 0 and seq.returncode == 0, (ctrl.stderr.read(), seq.stderr.read())


def test_a_channel_the_configuration_does_not_name_is_said_to_be_ours(monkeypatch, capsys):
    """CAN_INTERFACE=socketcan alone was reported as 'socketcan:vcan0 from python-can's
    configuration', though vcan0 was lvvactl's default (outside tester, issue 20)."""
    from lvvactl.cli import main

    for k in ("CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    monkeypatch.setenv("HOME", "/nonexistent")   # no ~/.canrc
    monkeypatch.setenv("CAN_INTERFACE", "socketcan")
    assert main(["plant", "--check"]) == 0
    assert "vcan0: lvvactl's default, the configuration names none" in capsys.readouterr().err
    monkeypatch.setenv("CAN_CHANNEL", "vcan1")
    assert main(["plant", "--check"]) == 0
    err = capsys.readouterr().err
    assert "socketcan:vcan1 from python-can's configuration" in err and "default" not in err
