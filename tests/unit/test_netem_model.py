"""The impairment models, pure and seeded: invented arrival times in, decisions out."""

from __future__ import annotations

import numpy as np
import pytest
from pydantic import ValidationError

from sim_vehicles.netem.impairment import Burst, Impairment, Outage, parse_burst, parse_outage
from sim_vehicles.netem.model import DOWN, UP, DirectionModel, Fate, stream

pytestmark = pytest.mark.unit

N = 20_000


def run(imp: Impairment, seed: int = 1, n: int = N, gap: float = 0.01, direction: str = UP):
    """Decisions for ``n`` datagrams arriving every ``gap`` seconds."""
    m = DirectionModel(imp, stream(seed, direction))
    return m, [m.decide(i * gap) for i in range(n)]


def fates(decisions) -> list[str]:
    return [d.fate.value for d in decisions]


def test_same_seed_same_decisions_other_seed_other_decisions():
    imp = Impairment(
        loss=0.2, reorder=0.1, duplicate=0.05, delay_s=0.05, jitter_s=0.025, burst=Burst(p=0.02, r=0.3)
    )
    _, a = run(imp, seed=7)
    _, b = run(imp, seed=7)
    _, c = run(imp, seed=8)
    assert a == b
    assert fates(a) != fates(c)


def test_directions_draw_from_independent_streams():
    imp = Impairment(loss=0.3)
    _, up = run(imp, seed=3, direction=UP)
    _, down = run(imp, seed=3, direction=DOWN)
    assert fates(up) != fates(down)


def test_changing_the_loss_leaves_the_other_draws_in_place():
    """Runs at two loss levels with one seed differ by the loss alone: delays of surviving datagrams agree."""
    base = {"delay_s": 0.05, "jitter_s": 0.025, "reorder": 0.0}
    _, lossless = run(Impairment(**base), n=2000)
    _, lossy = run(Impairment(loss=0.2, **base), n=2000)
    for i, (a, b) in enumerate(zip(lossless, lossy)):
        if b.fate is Fate.SENT:  # same delay draw; the queue ahead is a subset, so it leaves no later
            assert i * 0.01 + 0.025 - 1e-12 <= b.departures[0] <= a.departures[0] + 1e-12
    lost = {i for i, d in enumerate(lossy) if d.fate is Fate.LOST}
    _, more = run(Impairment(loss=0.4, **base), n=2000)
    assert lost <= {i for i, d in enumerate(more) if d.fate is Fate.LOST}  # a higher loss loses a superset


@pytest.mark.parametrize("p", [0.1, 0.2, 0.4])
def test_independent_loss_rate(p):
    m, _ = run(Impairment(loss=p))
    rate = m.stats.lost / N
    assert abs(rate - p) < 4 * np.sqrt(p * (1 - p) / N)
    assert m.stats.sent == N - m.stats.lost


def test_gilbert_elliott_mean_loss_and_bursts():
    b = Burst(p=0.02, r=0.25)  # mean loss 0.0741, mean burst 4 datagrams
    _, d = run(Impairment(burst=b), n=100_000)
    lost = np.array([x.fate is Fate.BURST for x in d])
    assert abs(lost.mean() - b.mean_loss) < 0.01
    # bursts: runs of losses are much longer than independent loss at the same rate would give (1 / (1 - q))
    edges = np.flatnonzero(np.diff(np.r_[0, lost.astype(int), 0]))
    runs = edges[1::2] - edges[::2]
    assert runs.mean() == pytest.approx(1 / b.r, rel=0.1)
    assert runs.mean() > 3 / (1 - b.mean_loss)


def test_delay_and_jitter_bounds_and_order_kept():
    _, d = run(Impairment(delay_s=0.05, jitter_s=0.025), gap=0.002)
    deps = np.array([x.departures[0] for x in d])
    arrivals = np.arange(N) * 0.002
    lag = deps - arrivals
    assert lag.min() >= 0.025 - 1e-9
    assert np.all(np.diff(deps) >= 0)  # jitter alone never reorders (a radio is a queue)
    assert lag.max() <= 0.075 + 1e-9  # each leaves behind the latest raw departure so far, itself <= +75 ms


def test_reorder_share_and_real_overtaking():
    m, d = run(Impairment(reorder=0.1, reorder_gap_s=0.05))
    assert abs(m.stats.reordered / N - 0.1) < 0.01
    order = np.argsort([x.departures[0] for x in d], kind="stable")
    overtaken = sum(1 for i, j in enumerate(order) if j != i)
    assert overtaken > 0.1 * N  # held-back datagrams leave after later ones
    held = [i for i, x in enumerate(d) if x.reordered]
    assert all(d[i].departures[0] >= i * 0.01 + 0.05 for i in held)


def test_duplicates_leave_twice():
    m, d = run(Impairment(duplicate=0.05))
    assert abs(m.stats.duplicated / N - 0.05) < 0.01
    assert m.stats.sent == N + m.stats.duplicated
    assert all(len(x.departures) == 2 for x in d if x.duplicated)


def test_scheduled_and_signalled_outages_drop_everything_inside_only():
    imp = Impairment(outages=(Outage(start_s=10.0, duration_s=5.0),))
    m = DirectionModel(imp, stream(0, UP))
    times = np.arange(0, 30, 0.1)
    d = {round(t, 1): m.decide(t) for t in times[times < 20]}
    assert all(x.fate is Fate.OUTAGE for t, x in d.items() if 10.0 <= t < 15.0)
    assert all(x.fate is Fate.SENT for t, x in d.items() if t < 10.0 or t >= 15.0)
    m.start_outage(20.0, 2.0)
    assert m.decide(21.9).fate is Fate.OUTAGE and m.decide(22.0).fate is Fate.SENT


def test_outage_does_not_shift_the_stream():
    """An outage consumes its draws: after it, the decisions are those of the same run without it."""
    imp = Impairment(loss=0.3)
    _, plain = run(imp, n=1000)
    _, cut = run(Impairment(loss=0.3, outages=(Outage(start_s=2.0, duration_s=1.0),)), n=1000)
    assert fates(plain)[300:] == fates(cut)[300:]


def test_bad_values_are_refused_with_the_field():
    with pytest.raises(ValidationError, match="loss"):
        Impairment(loss=1.5)
    with pytest.raises(ValidationError, match="jitter 30 ms is larger than the delay 10 ms"):
        Impairment(delay_s=0.01, jitter_s=0.03)
    with pytest.raises(ValueError, match="expected P:R"):
        parse_burst("0.1")
    with pytest.raises(ValidationError, match="r"):
        parse_burst("0.1:0")
    with pytest.raises(ValueError, match="START:DURATION"):
        parse_outage("5")
    assert parse_outage("12.5:5") == Outage(start_s=12.5, duration_s=5.0)
    assert parse_burst("0.05:0.3:0:0.8") == Burst(p=0.05, r=0.3, loss_good=0.0, loss_bad=0.8)
