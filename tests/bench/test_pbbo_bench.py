"""The PbBO benchmark end to end at a size that runs in seconds: it must keep printing what it claims."""

import json

import pytest

from exo_bench.pbbo import _paired_text, few_sessions, main, paired_difference, summarize, worst_sessions
from exo_bench.pbbo_speed import votes_to


@pytest.mark.slow
def test_bench_pbbo_prints_both_sets_rules_latency_and_speed_part(tmp_path, capsys):
    argv = ["--wearers", "2", "--seeds", "1", "--votes", "3", "--validation", "1", "--latency-repeats", "1", "--toy-iterations", "2"]
    assert main([*argv, "--no-botorch", "--speed-wearers", "1", "--at-votes", "2", "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    for words in ("tuning wearers (rmse, phase_weighted", "held-out wearers (l1_early", "worst 10%", "No-W (GP-UCB)", "PbBO (paper exact)",
                  "last (Algorithm 2)", "vote -> next proposal at t=3: 2,000 candidates", "votes until true VA >= 0.95 at 1.4 m/s",
                  "early stop (expected VA >= 0.9", "PbBO's worst sessions: ",
                  "vote -> next proposal at vote 3, 1.4 m/s (median): speed-aware",
                  "carried votes' noise factor at the end (0: left out): ",
                  "final f(best) ", "PbBO minus each method, same sessions", "No-W (GP-UCB) ",
                  "stopping rule on PbBO's sessions of the held-out wearers: settled (JND", "votes used: median 3, p90 3",
                  "loss against 3 votes +0.0000", "a wearer-day (0.6, 1, 1.4 m/s, each from scratch)",
                  "at 2 votes, held-out wearers: PbBO true VA mean", "PbBO minus No-W by kind (paired",
                  "speed-aware sessions that stop by the rule, held-out wearers (1 wearers)", "walking per wearer-day"):  # fmt: skip
        assert words in out, words
    report = json.loads((tmp_path / "bench_pbbo.json").read_text())
    assert set(report["sets"]) == {"tuning", "held-out"} and set(report["speed"]) == {"tuning", "held-out"}
    speed = report["speed"]["held-out"]
    assert sum(speed["prior_factor_at_end"].values()) == 1 and speed["latency_ms_median_last_vote"]["speed_aware"] > 0
    held = report["sets"]["held-out"]["PbBO"]
    assert held["sessions"] == 2 and 0.0 <= held["true_va"]["worst"] <= held["true_va"]["worst_decile"] <= held["true_va"]["mean"] <= 1.0
    assert set(held["rules"]) == {"robust", "lcb", "mean", "last (Algorithm 2)"}
    worst = held["worst_sessions"]
    assert worst[0]["true_va"] == held["true_va"]["worst"] and worst[0]["kind"] in ("l1_early", "worst_phase")
    assert {(w["wearer"], w["seed"]) for w in worst} == {(0, 0), (1, 0)}
    assert (tmp_path / "bench_pbbo.png").exists()
    stopping = held["stopping"]
    assert stopping["votes"]["median"] == 3 and stopping["loss"]["mean"] == 0.0  # 3 votes: the rule's maximum
    assert stopping["walking_min"]["day_fixed"] > stopping["walking_min"]["session_1mps_fixed"] > 0
    assert set(held["at_votes"]["by_kind"]) <= {"l1_early", "worst_phase"}
    chain = report["speed"]["held-out"]["stopping"]
    day = chain["wearer_day_min"]
    assert chain["1.4"]["votes_median"] <= 3 and day["rule_speed_aware_mean"] <= day["fixed_from_scratch"]
    paired = report["sets"]["held-out"]["PbBO"]["paired"]
    assert set(paired) == {"No-W (GP-UCB)", "PbBO (paper exact)", "Random search"}
    assert all(p["sessions"] == 2 and p["ahead"] + p["behind"] + p["level"] == 2 for p in paired.values())


def test_summaries():
    s = summarize([1.0, 0.5, 0.9, 0.8, 0.7, 0.95, 0.99, 0.97, 0.96, 0.98, 0.2])
    assert s["worst"] == 0.2 and s["worst_decile"] == 0.2 and s["median"] == 0.95
    rs = [{"true_va": v} for v in (0.9, 0.5, 0.7, 0.5)]
    assert [r["true_va"] for r in worst_sessions(rs)] == [0.5, 0.5, 0.7] and worst_sessions(rs)[0] is rs[1]
    assert votes_to([0.5, 0.96, 0.9], 0.95) == 1 and votes_to([0.5, 0.6], 0.95) == 2


def test_paired_difference_matches_sessions_by_wearer_and_seed_not_by_order():
    def rs(*rows):
        return [{"wearer": w, "seed": s, "true_va": v} for w, s, v in rows]

    results = {"A": rs((0, 0, 0.9), (0, 1, 0.8), (1, 0, 1.0)), "B": rs((1, 0, 0.7), (0, 0, 0.9), (0, 1, 0.9))}
    p = paired_difference(results, "A", "B")
    assert (p["sessions"], p["wearers"]) == (3, 2) and (p["ahead"], p["behind"], p["level"]) == (1, 1, 1)
    # differences 0.0, -0.1 (wearer 0) and +0.3 (wearer 1): mean 0.0667; residual sums -0.2333
    # and +0.2333; se = sqrt(2 / 1 * 2 * 0.2333**2) / 3 = 0.1556 (0.1202 if sessions were the units)
    assert p["mean"] == pytest.approx(0.2 / 3) and p["se"] == pytest.approx(0.15556, abs=1e-5)
    balanced = paired_difference({"A": rs((0, 0, 1.0), (0, 1, 0.9), (1, 0, 0.5), (1, 1, 0.6)), "B": rs((0, 0, 0.8), (0, 1, 0.9),
                                  (1, 0, 0.5), (1, 1, 0.2))}, "A", "B")  # fmt: skip
    # per wearer 0.1 and 0.2: as many sessions each, so the se of the wearers' means, 0.05
    assert balanced["mean"] == pytest.approx(0.15) and balanced["se"] == pytest.approx(0.05)
    few = paired_difference(results | {"C": rs((1, 0, 0.5))}, "A", "C")  # a slow method on one wearer: no error bar
    assert (few["sessions"], few["mean"], few["se"]) == (1, pytest.approx(0.5), None)
    assert _paired_text(few) == "+0.5000 +/- n/a (1/0/0 of 1)"
    with pytest.raises(ValueError, match="share no session"):
        paired_difference(results | {"D": rs((5, 5, 0.5))}, "A", "D")


def test_a_slow_method_runs_one_seed_of_many_wearers_before_a_second_seed():
    assert few_sessions(24, 8, 8) == [(w, 0) for w in range(8)]
    assert few_sessions(3, 2, 5) == [(0, 0), (1, 0), (2, 0), (0, 1), (1, 1)]
    assert few_sessions(2, 1, 8) == [(0, 0), (1, 0)]


@pytest.mark.slow
def test_a_slow_method_is_compared_with_pbbo_on_its_own_sessions(tmp_path, capsys, monkeypatch):
    """The BoTorch row's sessions (seed 0 of each wearer first) against PbBO's on the same ones,
    with a cheap stand-in for BoTorch so that the path runs without torch."""
    import exo_bench.pbbo as bp
    from exo_pbbo import RandomSearch

    real = bp.method_factories

    def with_slow(include_botorch, quiet=False, pbbo=None):
        out = {k: v for k, v in real(False, quiet, pbbo).items() if k in ("PbBO", "No-W (GP-UCB)")}
        return out | ({"BoTorch stand-in": lambda b, s: RandomSearch(b, seed=s)} if include_botorch else {})

    monkeypatch.setattr(bp, "method_factories", with_slow)
    argv = ["--part", "wearers", "--sets", "tuning", "--wearers", "3", "--seeds", "2", "--votes", "2", "--validation", "0",
            "--botorch-sessions", "3", "--latency-repeats", "1", "--toy-iterations", "2", "--out", str(tmp_path)]  # fmt: skip
    assert main(argv) == 0
    assert "BoTorch stand-in (3 sessions)" in capsys.readouterr().out
    tuning = json.loads((tmp_path / "bench_pbbo.json").read_text())["sets"]["tuning"]
    ran = {(r["wearer"], r["seed"]) for r in tuning["BoTorch stand-in"]["per_session"]}
    assert ran == {(0, 0), (1, 0), (2, 0)}
    pbbo_seed0 = [r["true_va"] for r in tuning["PbBO"]["per_session"] if r["seed"] == 0]
    assert tuning["BoTorch stand-in"]["pbbo_same_sessions"] == summarize(pbbo_seed0)
    assert tuning["PbBO"]["paired"]["BoTorch stand-in"]["sessions"] == 3
    assert tuning["PbBO"]["paired"]["No-W (GP-UCB)"]["sessions"] == 6


@pytest.mark.slow
def test_bench_pbbo_runs_the_pbbo_row_with_other_settings_and_refuses_bad_ones(tmp_path, capsys):
    argv = ["--part", "wearers", "--sets", "tuning", "--wearers", "1", "--seeds", "1", "--votes", "2", "--validation", "0",
            "--latency-repeats", "1", "--toy-iterations", "2", "--no-botorch", "--out", str(tmp_path)]  # fmt: skip
    assert main([*argv, "--pbbo", "beta0=6", "--pbbo", "theta_factors=[0.5, 1.0]"]) == 0
    assert "the PbBO row with beta0=6, theta_factors=[0.5, 1.0]" in capsys.readouterr().out
    assert json.loads((tmp_path / "bench_pbbo.json").read_text())["config"]["pbbo"] == {"beta0": 6, "theta_factors": [0.5, 1.0]}
    refused = (("beta0=-1", "PbBO.beta0: expected a value >= 0"), ("nope=1", "'nope' is not a PbBO setting"), ("beta0", "KEY=VALUE"),
               ("seed=3", "'seed' is not a PbBO setting"), ("recommend=7", "PbBO.recommend"))  # fmt: skip
    for bad, words in refused:
        with pytest.raises(SystemExit) as err:
            main([*argv, "--pbbo", bad])
        assert err.value.code == 2 and words in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:
        main([*argv, "--botorch-sessions", "0"])
    assert err.value.code == 2 and "--botorch-sessions must be >= 1" in capsys.readouterr().err
    with pytest.raises(SystemExit) as err:  # the speed part and the latency line have no PbBO row to change
        main(["--part", "speed", "--pbbo", "beta0=6", "--out", str(tmp_path)])
    assert err.value.code == 2 and "use it with --part wearers" in capsys.readouterr().err


@pytest.mark.slow
def test_bench_pbbo_draws_other_wearers_of_the_same_kinds_on_request(tmp_path, capsys):
    argv = ["--sets", "tuning", "--wearers", "2", "--seeds", "1", "--votes", "2", "--validation", "0", "--speed-wearers", "1",
            "--latency-repeats", "1", "--toy-iterations", "2", "--no-botorch", "--out", str(tmp_path)]  # fmt: skip
    va = []
    for first in ("0", "500"):
        assert main([*argv, "--part", "wearers", "--first-wearer", first]) == 0
        out = capsys.readouterr().out
        assert ("wearers from 500" in out) == (first == "500") and "tuning wearers (rmse, phase_weighted" in out
        report = json.loads((tmp_path / "bench_pbbo.json").read_text())
        assert report["config"]["first_wearer"] == int(first)
        va.append(report["sets"]["tuning"]["PbBO"]["true_va"]["mean"])
    assert va[0] != va[1]  # other wearers, other sessions
    assert main([*argv, "--part", "speed", "--first-wearer", "500"]) == 0
    assert "speed-aware sessions, tuning wearers (1 wearers from 500," in capsys.readouterr().out
    # none may share a wearer with the default draw (0 and 1 here) or reach the next block of seeds
    for bad in ("-1", "1", "49999"):
        with pytest.raises(SystemExit) as err:
            main([*argv, "--first-wearer", bad])
        assert (
            err.value.code == 2
            and "--first-wearer must be 0 or from 2 to 49998: its wearers must be none of the default draw's (0 to 1)"
            in capsys.readouterr().err
        )


def test_stopping_figures_and_walking_minutes():
    from exo_bench.pbbo_stopping import clustered_paired, stop_figures, walking_minutes
    from exo_pbbo.settings import StoppingSettings, load_pbbo_config

    protocol = load_pbbo_config().protocol
    # 25 comparisons of 2 x 10 strides at the 1.0 m/s cycle time of v = 7.2 exp(-2 T) + 0.2 (T = ln 9 / 2 = 1.0986 s)
    assert walking_minutes(20, protocol, 1.0) == pytest.approx(25 * 20 * 1.0986 / 60, rel=1e-4)
    assert walking_minutes(10, protocol, 1.4) < walking_minutes(10, protocol, 1.0) < walking_minutes(20, protocol, 1.0)
    assert clustered_paired([0.1, 0.2], ["a", "b"]) == (pytest.approx(0.15), pytest.approx(0.05))
    x = [15.0, 5.0, 37.0, 1.0, 65.0, -9.0]
    settled = {"recs": [x] * 20, "p_beats": [0.99] * 20, "va_curve": [0.9] * 7 + [0.95] * 13, "wearer": 0}
    moving = {"recs": [[15.0, b, 37.0, 1.0, 65.0, -9.0] for b in range(20)], "p_beats": [0.99] * 20, "va_curve": [1.0] * 20, "wearer": 1}
    f = stop_figures([settled, moving], StoppingSettings(min_votes=6, settled_votes=5, p_beats=0.7, jnd_nm=0.4), 20)
    assert f["used"] == [6, 20]  # settled from the start: stops at min_votes; never settled: the maximum
    assert f["loss"]["mean"] == pytest.approx((0.95 - 0.9) / 2) and f["true_va"]["worst"] == 0.9
