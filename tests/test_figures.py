"""The figures' words and layout (report.plots, report.plots_recorded, physics.commands labels): every
legend lies outside every panel (off the data) and inside the figure; a recorded log's cost figure has no threshold
line and calls its second curve validation; friction_map.png's axes ignore outliers; command labels are rounded.

Each figure is drawn from synthetic inputs and caught at ``save_figure`` (its file is still written)."""
from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch

from lugre_torch.report import plots, plots_recorded
from lugre_torch.physics.commands import format_number, make_command, motion_start, sine, time_grid

N, ROWS = 400, 3


@pytest.fixture
def figures(monkeypatch):
    """The figures the plot functions save, {file name: figure}, each drawn (its layout done) when saved."""
    caught: dict[str, object] = {}
    original = plots.save_figure

    def catch(fig, path, **kwargs):
        original(fig, path, **kwargs)
        fig.canvas.draw()
        fig.test_renderer = fig.canvas.get_renderer()  # pyplot's close detaches the canvas afterwards
        caught[Path(path).name] = fig

    monkeypatch.setattr(plots, "save_figure", catch)
    monkeypatch.setattr(plots_recorded, "save_figure", catch)
    return caught


def legends(fig) -> list:
    found = list(fig.legends)
    for ax in fig.axes:
        if ax.get_legend() is not None:
            found.append(ax.get_legend())
    return found


def assert_legends_off_the_data(fig, name: str) -> None:
    """Every legend: no overlap with any panel's plotting area, and whole inside the figure."""
    renderer = fig.test_renderer
    found = legends(fig)
    assert found, f"{name}: no legend"
    fig_box = fig.bbox
    for leg in found:
        box = leg.get_window_extent(renderer)
        for ax in fig.axes:
            assert not box.overlaps(ax.get_window_extent(renderer)), f"{name}: a legend lies over a panel"
        assert (box.x0 >= fig_box.x0 - 1 and box.y0 >= fig_box.y0 - 1 and box.x1 <= fig_box.x1 + 1
                and box.y1 <= fig_box.y1 + 1), f"{name}: a legend is cut off by the figure's edge"


def trajectory_result():
    t = np.arange(N) * 5e-4
    v_ref = np.tile(0.04 * np.sin(np.pi * t), (ROWS, 1))
    v = v_ref - 1e-4 * np.sin(50 * t) * np.arange(1, ROWS + 1)[:, None]
    friction = np.tile(20 * np.tanh(v_ref[0] / 1e-3), (ROWS, 1))
    return SimpleNamespace(t=t, v_ref=v_ref, v=v, v_meas=v + 1e-5, friction=friction, compensation=0.9 * friction)


class Run:
    """A compensate run's stand-in: compensators in blocks of ROWS rows (encoder phases)."""

    def __init__(self, cmd, names):
        self.cmd, self.names = cmd, names
        res = trajectory_result()
        k = len(names) * ROWS
        t = cmd.t
        self.res = SimpleNamespace(t=t, v_ref=np.tile(cmd.v, (k, 1)),
                                   v=np.tile(cmd.v, (k, 1)) - 1e-4 * np.cos(t)[None, :] * np.arange(k)[:, None],
                                   friction=np.tile(20 * np.tanh(cmd.v / 1e-3), (k, 1)),
                                   compensation=np.tile(19 * np.tanh(cmd.v / 1e-3), (k, 1)))
        del res

    def rows(self, name):
        i = self.names.index(name)
        return range(i * ROWS, (i + 1) * ROWS)

    def row(self, name):
        return self.rows(name)[0]


def test_simulated_figures_put_their_legends_off_the_data(tmp_path, figures):
    plots.plot_trajectory(trajectory_result(), tmp_path / "trajectory.png", title="t", phases=True)
    history = {"initial_cost": 1.0, "cost": [0.5, 0.1, 0.02], "heldout_cost": [0.6, 0.2, 0.03]}
    plots.plot_cost(history, 0.01, tmp_path / "cost.png", "LuGre MBNN, region 'start'")
    rec = SimpleNamespace(v_meas=torch.full((1, N), 0.01), v=torch.full((1, N), 0.0101),
                          friction=torch.ones(1, N), labels=["start a=30 mm/s m=4 1/s"])
    plots.plot_friction_estimate(rec, torch.ones(1, N) * 0.9, 5e-4, tmp_path / "friction_heldout.png")
    names = ["none", "mbnn", "oracle", "identified_lugre", "true_friction"]
    t = time_grid(2.0, 5e-3)
    runs = {case: Run(make_command(cmd, t), names) for case, cmd in
            (("table2_3", "sin_pi"), ("table4", "sin_0.4pi"), ("table5", "sin_2pi"))}
    cases = {"table2_3": SimpleNamespace(regions={"motion start": (0.0, 0.3), "1st reversal": (0.9, 1.2),
                                                  "2nd reversal": (1.9, 2.0)}),
             "table4": SimpleNamespace(regions={"motion start": (0.0, 0.5)}),
             "table5": SimpleNamespace(regions={"reversal": (0.4, 0.7)})}
    plots.compensation_figures(runs, cases, tmp_path)
    assert sorted(figures) == sorted(["trajectory.png", "cost.png", "friction_heldout.png", "fig11.png",
                                      "fig12.png", "fig13.png", "fig14.png"])
    for name, fig in figures.items():
        assert (tmp_path / name).stat().st_size > 0
        assert_legends_off_the_data(fig, name)


def log_prep(n=2000, dt=1e-3):
    t = np.arange(n) * dt
    log = SimpleNamespace(t=t, v=0.05 * np.sin(2 * np.pi * t), n=n, path="/x/DATA_EMPS.mat")
    train = SimpleNamespace(u=np.zeros((3, 300)), start=np.array([50, 50, 50]))
    return SimpleNamespace(log=log, train=train, train_windows=SimpleNamespace(starts=np.array([100, 400, 700])),
                           validation_windows=SimpleNamespace(starts=np.array([1000])), train_span=(0, 1600))


def test_recorded_figures_put_their_legends_off_the_data(tmp_path, figures):
    plots_recorded.plot_windows(log_prep(), "all", tmp_path / "windows.png")
    t = np.arange(1000) * 1e-3
    measured = {"force": np.sin(t), "velocity": 0.05 * np.cos(t), "position": 0.05 * np.sin(t)}
    simulated = {m: {k: 1.01 * x for k, x in measured.items()} for m in ("coulomb_viscous", "lugre", "mbnn")}
    plots_recorded.plot_simulations(t, measured, simulated, tmp_path / "simulation.png", "EMPS")
    v = np.linspace(-0.1, 0.1, 500)
    plots_recorded.plot_friction_maps(v, 20 * np.tanh(v / 1e-3), {"lugre": 19 * np.tanh(v / 1e-3),
                                                                   "mbnn": 20 * np.tanh(v / 1e-3)},
                                      tmp_path / "friction_map.png", "EMPS")
    assert sorted(figures) == ["friction_map.png", "simulation.png", "windows.png"]
    for name, fig in figures.items():
        assert_legends_off_the_data(fig, name)


def threshold_lines(fig) -> list:
    return [line for ax in fig.axes for line in ax.lines if str(line.get_label()).startswith("threshold")]


def legend_texts(fig) -> list[str]:
    return [t.get_text() for leg in legends(fig) for t in leg.get_texts()]


def test_the_threshold_is_drawn_for_simulated_records_only(tmp_path, figures):
    """The paper's stop threshold belongs to the simulated plant: a log's cost figure (a run with a validation
    score, or recorded=True) has no threshold line, and its dashed curve is the validation part's cost."""
    history = {"initial_cost": 900.0, "cost": [500.0, 400.0], "heldout_cost": [600.0, 450.0]}
    plots.plot_cost(history, 0.01, tmp_path / "simulated.png")
    plots.plot_cost({**history, "select": [0.7, 0.6, 0.5]}, 0.01, tmp_path / "log.png")
    plots.plot_cost(history, 0.01, tmp_path / "log_explicit.png", recorded=True)
    plots.plot_cost(history, None, tmp_path / "none.png")
    assert len(threshold_lines(figures["simulated.png"])) == 1  # the control: the line is there to be found
    assert "held-out E" in legend_texts(figures["simulated.png"])
    for name in ("log.png", "log_explicit.png"):
        fig = figures[name]
        assert threshold_lines(fig) == [], name
        assert all(not np.allclose(line.get_ydata(), 0.01) for ax in fig.axes for line in ax.lines), name
        assert "validation E" in legend_texts(fig) and "held-out E" not in legend_texts(fig), name
        assert fig.axes[0].get_ylim()[0] > 1.0, name  # the scale is the log's costs', not stretched to 0.01
    assert threshold_lines(figures["none.png"]) == []


def test_a_logs_friction_figure_names_the_inverse_model_and_the_validation_window(tmp_path, figures):
    v = torch.full((1, N), 0.01)
    rec = SimpleNamespace(v_meas=v, v=v, friction=torch.ones(1, N), labels=["t=12.00s"])
    plots.plot_friction_estimate(rec, torch.ones(1, N) * 0.9, 1e-3, tmp_path / "friction_heldout.png")
    fig = figures["friction_heldout.png"]
    assert "inverse model (measured)" in legend_texts(fig) and "true friction" not in legend_texts(fig)
    assert fig.axes[0].get_title() == "validation window t=12.00s"


def test_friction_map_limits_ignore_a_planted_outlier(tmp_path, figures):
    rng = np.random.default_rng(0)
    v = rng.uniform(-0.1, 0.1, 5000)
    inverse = 20 * np.tanh(v / 1e-3) + rng.normal(0, 1, v.size)
    inverse[17] = 5e3  # an acceleration spike of the inverse model
    v_out = v.copy()
    v_out[99] = 3.0  # a velocity glitch, 30x the motion's
    plots_recorded.plot_friction_maps(v_out, inverse, {"mbnn": 20 * np.tanh(v / 1e-3)}, tmp_path / "friction_map.png")
    ax = figures["friction_map.png"].axes[0]
    lo, hi = ax.get_ylim()
    assert hi < 100 and lo > -100  # the outlier (5e3 N) is off the axes, not their scale
    assert lo < -20 and hi > 20  # the bulk of the map (+-21 N) is on them
    x_lo, x_hi = ax.get_xlim()
    assert x_hi < 500 and x_lo > -500 and x_lo < -95 and x_hi > 95  # mm/s: the 3000 mm/s glitch is off
    # without the outliers the limits hardly move
    assert np.allclose(plots_recorded.robust_limits(np.delete(inverse, 17), 20 * np.tanh(v / 1e-3)), (lo, hi),
                       rtol=0.05)


@pytest.mark.parametrize("value, text", [(36.2176, "36.2"), (7.29068, "7.29"), (40.0, "40"), (0.4, "0.4"),
                                         (2.0, "2"), (125.6, "126"), (0.000123456, "0.000123"), (3617.0, "3620")])
def test_format_number_rounds_to_three_significant_digits(value, text):
    assert format_number(value) == text


def test_command_labels_are_rounded():
    t = time_grid(1.0, 5e-4)
    assert sine(t, 36.2176, 7.29068 * np.pi).label == "36.2 sin(7.29 pi t) mm/s"
    assert motion_start(t, 33.3333333, 4.123456).label == "start a=33.3 mm/s m=4.12 1/s"
    # the paper's commands keep their names' numbers
    assert make_command("sin_0.4pi", t).label == "40 sin(0.4 pi t) mm/s"
    assert make_command("sin_2pi", t).label == "70 sin(2 pi t) mm/s"
    assert make_command("sin_pi", t).label == "40 sin(pi t) mm/s"  # as the paper writes it
