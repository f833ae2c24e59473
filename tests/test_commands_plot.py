"""``robotctl plot value`` and ``robotctl plot curve``: PNGs, and one-line errors for bad input."""

import json

import pytest

from robotctl.cli import main
from robotctl.learners import make_learner
from robotctl.plots import headline, learning_curve

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory):
    path = tmp_path_factory.mktemp("ckpt") / "checkpoint.npz"
    make_learner("wirefit", state_dim=2, action_dim=2, seed=0).save(path)
    return path


def summary(*finals, explore=True) -> dict:
    episodes = [{"index": i, "final_distance": f, "steps": 10} for i, f in enumerate(finals)]
    if explore:
        for e in episodes:
            e["explore_p"] = 0.5
    return {"task": "centre", "learner": "wirefit", "seed": 0, "episodes": episodes}


def write(path, data):
    path.write_text(data if isinstance(data, str) else json.dumps(data))
    return path


def plot_fails(argv, capsys) -> str:
    """Run ``robotctl plot argv``; it must exit 1 with one line on stderr, returned."""
    assert main(["plot", *map(str, argv)]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith("robotctl plot: error: ") and "\n" not in err
    return err


def test_plot_value_writes_a_png(tmp_path, checkpoint, capsys):
    out = tmp_path / "q.png"
    argv = ["value", "--checkpoint", checkpoint, "--state", "0.3,0.6", "--out", out,
            "--resolution", "11"]
    assert main(["plot", *map(str, argv)]) == 0
    assert out.read_bytes().startswith(PNG)
    assert f"wrote {out}" in capsys.readouterr().out


@pytest.mark.parametrize(("extra", "message"), [
    (["--state", "nan,0.5"], "--state nan,0.5: expected finite values in [0, 1]"),
    (["--state", "1.5,0.2"], "--state 1.5,0.2: expected finite values in [0, 1]"),
    (["--state=-0.1,0.2"], "--state -0.1,0.2: expected finite values"),
    (["--state", "0.1,inf"], "--state 0.1,inf: expected finite values"),
    (["--state", "0.3,0.6", "--resolution", "100000"], "--resolution: expected 2 to 1001"),
    (["--state", "0.3,0.6", "--resolution", "1"], "--resolution: expected 2 to 1001"),
    (["--state", "0.3,0.6", "--out", "{tmp}/typo/q.png"], "folder {tmp}/typo does not exist"),
    (["--state", "0.3,0.6", "--out", "{tmp}"], "is a folder"),
])
def test_plot_value_bad_input_is_refused_before_loading(tmp_path, capsys, extra, message):
    # the checkpoint does not exist: every one of these is refused before it is read
    argv = ["value", "--checkpoint", tmp_path / "missing.npz", "--out", tmp_path / "q.png"]
    err = plot_fails([*argv, *(str(a).format(tmp=tmp_path) for a in extra)], capsys)
    assert message.format(tmp=tmp_path) in err
    assert not (tmp_path / "typo").exists() and not (tmp_path / "q.png").exists()


def test_plot_value_refuses_to_overwrite_the_checkpoint(checkpoint, capsys):
    before = checkpoint.read_bytes()
    err = plot_fails(["value", "--checkpoint", checkpoint, "--state", "0.3,0.6",
                      "--out", checkpoint], capsys)
    assert f"is the input {checkpoint}" in err
    assert checkpoint.read_bytes() == before


def test_plot_value_state_of_the_wrong_length(tmp_path, checkpoint, capsys):
    err = plot_fails(["value", "--checkpoint", checkpoint, "--state", "0.3",
                      "--out", tmp_path / "q.png"], capsys)
    assert "--state: expected 2 values, got 1" in err


def test_plot_curve_copes_with_null_final_distances(tmp_path, capsys):
    a = write(tmp_path / "a.json", summary(None, 0.4, None, 0.2))
    b = write(tmp_path / "b.json", summary(0.3, float("nan"), 0.1, explore=False))
    out = tmp_path / "curves.png"
    assert main(["plot", "curve", str(a), str(b), "--out", str(out)]) == 0
    assert out.read_bytes().startswith(PNG)
    assert f"wrote {out}" in capsys.readouterr().out


def test_plot_curve_draws_an_rf_tasks_return(tmp_path, monkeypatch):
    """The obstacle and wall tasks have no distance: their curve is the return per episode."""
    drawn = {}
    monkeypatch.setattr("robotctl.commands.plot.learning_curve",
                        lambda summaries, out: drawn.update(summaries))
    rf = {"task": "obstacle", "learner": "rbf", "seed": 0,
          "episodes": [{"index": i, "final_distance": None, "return": r}
                       for i, r in enumerate([12.0, 40.0])]}
    assert main(["plot", "curve", str(write(tmp_path / "o.json", rf)),
                 "--out", str(tmp_path / "o.png")]) == 0
    assert headline(drawn) == "return"
    assert headline({"c": summary(0.1)}) == "final_distance"
    out = tmp_path / "real.png"
    learning_curve({"rf": rf}, out)
    assert out.read_bytes().startswith(PNG)


@pytest.mark.parametrize(("content", "message"), [
    ({"a": 1}, "not a run summary: no 'task', 'learner', 'seed', 'episodes'"),
    ([1, 2], "not a run summary: expected a JSON object, got a list"),
    ("{not json", "not a readable summary.json"),
    ({"task": "centre", "learner": "wirefit", "seed": 0}, "no 'episodes'"),
    ({**summary(), "episodes": {"0": 1}}, "'episodes' is not a list"),
    (summary(), "no episodes to plot"),
    ({**summary(), "episodes": [{"index": 0, "steps": 3}]}, "episode 0 has no 'final_distance'"),
    ({**summary(), "episodes": [{"final_distance": 0.1}]}, "episode 0 has no 'index'"),
    ({**summary(), "episodes": [3]}, "episode 0 is not an object"),
    (summary(0.1, "far"), "episode 1: 'final_distance' is not a number or null: 'far'"),
    (summary(None, None), "every final_distance is null"),
    ({"task": "wall", "learner": "rbf", "seed": 0,
      "episodes": [{"index": 0, "final_distance": None}]}, "episode 0: 'return' is not a number"),
])
def test_plot_curve_refuses_what_is_not_a_summary(tmp_path, capsys, content, message):
    path = write(tmp_path / "s.json", content)
    err = plot_fails(["curve", path, "--out", tmp_path / "c.png"], capsys)
    assert f"{path}: " in err and message in err
    assert not (tmp_path / "c.png").exists()


def test_plot_curve_out_checks(tmp_path, capsys):
    path = write(tmp_path / "s.json", summary(0.2))
    err = plot_fails(["curve", path, "--out", tmp_path / "typo" / "c.png"], capsys)
    assert f"folder {tmp_path / 'typo'} does not exist" in err
    err = plot_fails(["curve", path, "--out", path], capsys)
    assert f"is the input {path}" in err
    assert json.loads(path.read_text()) == summary(0.2)


@pytest.mark.parametrize(("argv", "says"), [
    (["plot"], ["learning curves", "examples:", "robotctl plot value --checkpoint",
                "robotctl plot curve runs/a/summary.json"]),
    (["plot", "value"], ["Draw Q(state, action)", "example: robotctl plot value --checkpoint"]),
    (["plot", "curve"], ["Draw the final distance", "example: robotctl plot curve runs/a"]),
])
def test_plot_help_says_what_it_does_with_an_example(capsys, argv, says):
    with pytest.raises(SystemExit) as e:
        main([*argv, "--help"])
    assert e.value.code == 0
    out = capsys.readouterr().out
    for text in says:
        assert text in out
