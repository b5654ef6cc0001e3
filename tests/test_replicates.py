"""Replicate searches (issue 34): the strategies' ask/tell on quadratics, the pooling of
replicates and the settled rule on synthetic tables (replicates that disagree are never
settled), the "auto" budget on a synthetic forward model whose answer is known (no physics),
the engine cache key (tolerance and scheme), and MJX and native replicates of a tiny case.

Everything but the last test runs on synthetic tables or a synthetic forward model
(``evaluate`` monkeypatched), so it simulates nothing; the last one compiles one small MJX
program (0.3 s falls, batches of 4: about 65 s on the 2-core VM when no other test compiled it
before; 12 s from the persistent cache), the price of any MJX engine test."""

import json
import math
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest

from fallsweep.config import load_config
from fallsweep.inverse import posterior as P
from fallsweep.inverse import replicates as RP
from fallsweep.inverse import search as S
from fallsweep.inverse.observation import Observation
from fallsweep.inverse.proposal import Proposal
from fallsweep.inverse.strategy import (CEM, GridSearch, PriorSampling, SearchSpace,
                                        StratifiedCEM, make_strategy)
from fallsweep.scenario import scenario_key

# --------------------------------------------------------------------------------------------
# Strategies: init / ask / tell over explicit state
# --------------------------------------------------------------------------------------------

QUAD = SearchSpace({"pitch_deg": {"range": [-20.0, 20.0]}, "roll_deg": {"range": [-20.0, 20.0]},
                    "yaw_deg": 0.0})
MIN = {"pitch_deg": 7.5, "roll_deg": -11.0}


def quad_scored(rows: pd.DataFrame, centre: dict) -> pd.DataFrame:
    d = sum((rows[k].to_numpy(float) - c) ** 2 for k, c in centre.items())
    out = pd.DataFrame({f"param.{k}": rows[k].to_numpy() for k in rows.columns})
    out["status"] = "ok"
    out["disc.total"] = d
    return out


def test_cem_ask_tell_converges_toward_the_minimum_of_a_quadratic():
    cem = CEM(QUAD, "cem", elite_fraction=0.2)
    state = cem.init(seed=4)
    first = None
    for _ in range(8):
        rows, asked = cem.ask(state, 64)
        assert len(rows) == 64 and list(rows.columns) == QUAD.names
        assert (rows["yaw_deg"] == 0.0).all()                 # a fixed value stays fixed
        scored = quad_scored(rows, MIN)
        new = cem.tell(asked, scored)
        # explicit state: ask and tell return new states and leave the old ones as they were
        assert asked.round == state.round + 1 and len(asked.sizes) == len(state.sizes) + 1
        assert new.pool is not None and (state.pool is None or len(state.pool) < len(new.pool))
        first = scored["disc.total"].min() if first is None else first
        state = new
    assert state.round == 8 and state.sizes == (64,) * 8
    assert state.proposals[0].kind == "prior" and state.proposals[-1].kind == "gauss"
    prior_sd = 40.0 / math.sqrt(12.0)
    for name, c in MIN.items():
        mu, sd = state.proposal.gauss[name]
        assert abs(mu - c) < 0.1 * prior_sd, (name, mu, c)
        assert sd < 0.2 * prior_sd
    assert state.pool["disc.total"].min() < 0.1 * first


def test_stratified_cem_refits_each_mode_toward_its_own_minimum():
    space = SearchSpace({"mode": {"values": ["walk_off", "push"]},
                         "pitch_deg": {"range": [-20.0, 20.0]}})
    strat = make_strategy("cem", space, budget=512)
    assert isinstance(strat, StratifiedCEM) and strat.stratified
    centre = {"walk_off": -9.0, "push": 12.0}
    state = strat.init(seed=1)
    for r in range(6):
        rows, state = strat.ask(state, 64)
        if r > 0:                              # every later round: an equal share per mode
            assert (rows["mode"] == "push").sum() == (rows["mode"] == "walk_off").sum() == 32
        d = (rows["pitch_deg"].to_numpy(float)
             - rows["mode"].map(centre).to_numpy(float)) ** 2
        scored = pd.DataFrame({"param.mode": rows["mode"], "param.pitch_deg": rows["pitch_deg"],
                               "status": "ok", "disc.total": d})
        state = strat.tell(state, scored)
    for mode, c in centre.items():
        mu, _ = state.strata[mode].gauss["pitch_deg"]
        assert abs(mu - c) < 2.0, (mode, mu, c)
    assert state.proposals[-1].kind == "stratified"


def test_prior_sampling_and_grid_strategies():
    prior = PriorSampling(QUAD, "sobol", plan="sobol")
    state = prior.init(seed=2)
    rows, state = prior.ask(state, 16)
    state = prior.tell(state, quad_scored(rows, MIN))
    assert state.proposal.kind == "prior"                  # the prior never moves
    rows2, state = prior.ask(state, 16)
    assert not rows2.equals(rows)                          # round 2: the plan with its own seed
    grid = GridSearch.of(QUAD, budget=30)
    st = grid.init(seed=0)
    rows, st = grid.ask(st, 30)
    assert st.done and len(rows) <= 30 and rows["pitch_deg"].nunique() >= 2
    assert st.proposals[0].kind == "uniform"
    assert isinstance(make_strategy("grid", QUAD, budget=30), GridSearch)
    assert type(make_strategy("cem", QUAD, budget=30)) is CEM


# --------------------------------------------------------------------------------------------
# Pooling and the settled rule on synthetic tables
# --------------------------------------------------------------------------------------------

MODE_SPACE = SearchSpace({"mode": {"values": ["walk_off", "push"]},
                          "pitch_deg": {"range": [0.0, 10.0]}})
LIKELIHOOD = {"rule": "likelihood", "mode_tau": 1.0}


def replicate_table(d_by_replicate: list) -> tuple[pd.DataFrame, list]:
    """A scored table of replicates [{mode: discrepancies}], drawn from the prior (equal
    weights), and their states."""
    rows, states, sid = [], [], 0
    for r, d_by_mode in enumerate(d_by_replicate):
        n = 0
        for mode, d in d_by_mode.items():
            for v in d:
                rows.append({"sample_id": sid, "search.replicate": r, "status": "ok",
                             "param.mode": mode, "param.pitch_deg": 5.0, "disc.total": v})
                sid += 1
                n += 1
        states.append(replace(CEM(MODE_SPACE).init(seed=r),
                              proposals=(Proposal(MODE_SPACE.marginals, "prior"),), sizes=(n,)))
    return pd.DataFrame(rows), states


def pooled_evidence(table, states):
    lw = S._pooled_weights(table, CEM(MODE_SPACE), states)
    _, info = P.likelihood_posterior(table, lw)
    ev = P.mode_evidence(table.assign(**{"search.log_weight": lw}), info["log_omega"],
                         {"walk_off": 0.5, "push": 0.5}, 1.0)
    return ev


def test_replicate_answers_pool_and_band_on_synthetic_tables():
    rng = np.random.default_rng(7)
    table, states = replicate_table([
        {"push": rng.uniform(0, 2, 20), "walk_off": rng.uniform(8, 12, 20)},
        {"push": rng.uniform(1, 3, 20), "walk_off": rng.uniform(6, 10, 20)}])
    reps = RP.replicate_answers(table, MODE_SPACE.marginals, states, ["walk_off", "push"],
                                LIKELIHOOD)
    assert [a["n"] for a in reps] == [40, 40] and [a["top"] for a in reps] == ["push", "push"]
    for r, a in enumerate(reps):        # each replicate's own shares of exp(-D / 2)
        sub = table[table["search.replicate"] == r]
        w = np.exp(-(sub["disc.total"] - sub["disc.total"].min()) / 2.0)
        expect = w[sub["param.mode"] == "push"].sum() / w.sum()
        assert a["mode_probabilities"]["push"] == pytest.approx(expect, rel=1e-9)
        assert a["best_disc"]["push"] == pytest.approx(sub.loc[sub["param.mode"] == "push",
                                                               "disc.total"].min())
    ev = RP.pool_modes(pooled_evidence(table, states).to_dict("records"), reps)
    for e in ev:                         # the answer's band holds the bootstrap and replicates
        ps = [a["mode_probabilities"][e["mode"]] for a in reps]
        assert e["replicate_min"] == min(ps) and e["replicate_max"] == max(ps)
        assert e["band_lo"] <= min(e["posterior_q05"], *ps) + 1e-12
        assert e["band_hi"] >= max(e["posterior_q95"], *ps) - 1e-12
    r = RP.convergence_check(ev, reps)
    assert r["settled"] and r["replicates_agree"] and r["bands_separate"]
    assert r["top"] == "push" and r["message"].startswith("the mode ranking holds over 2 ")
    # one replicate: never settled (the search noise is not measured)
    one = RP.convergence_check(ev, reps[:1])
    assert not one["settled"] and "one replicate" in one["message"]


def test_replicates_that_disagree_are_never_settled():
    """Replicate 0 found a few excellent pushes, replicate 1 never did and prefers the
    walk-off: the pooled bootstrap band alone would call the push settled (20 falls at D ~ 0
    carry it in every resample), the replicates say the search has not converged."""
    rng = np.random.default_rng(11)
    table, states = replicate_table([
        {"push": rng.uniform(0.0, 0.5, 20), "walk_off": rng.uniform(9, 12, 20)},
        {"push": rng.uniform(6.0, 8.0, 20), "walk_off": rng.uniform(3.0, 5.0, 20)}])
    reps = RP.replicate_answers(table, MODE_SPACE.marginals, states, ["walk_off", "push"],
                                LIKELIHOOD)
    assert [a["top"] for a in reps] == ["push", "walk_off"]
    ev0 = pooled_evidence(table, states)
    assert P.ranking_check(ev0)["settled"]           # the bootstrap of the pooled falls alone
    ev = RP.pool_modes(ev0.to_dict("records"), reps)
    r = RP.convergence_check(ev, reps)
    assert r["top"] == "push" and not r["settled"] and not r["replicates_agree"]
    assert r["replicate_tops"] == ["push", "walk_off"]
    assert "has not converged" in r["message"] and "rank different modes first" in r["message"]
    lo, hi = r["spread"]["push"]
    assert lo < 0.5 < hi and r["band"][0] <= lo


def test_pool_intervals_band_holds_every_replicate():
    cols = ["parameter", "given_mode", "q05", "q50", "q95"]
    pooled = pd.DataFrame([["pitch_deg", "any", 2.0, 3.0, 4.0]], columns=cols)
    reps = [{"intervals": pd.DataFrame([["pitch_deg", "any", 1.5, 2.5, 3.5]], columns=cols)},
            {"intervals": pd.DataFrame([["pitch_deg", "any", 2.5, 3.5, 4.5]], columns=cols)},
            {"intervals": pd.DataFrame([["pitch_deg", "any", np.nan, np.nan, np.nan]],
                                       columns=cols)}]
    iv = RP.pool_intervals(pooled, reps).iloc[0]
    assert (iv["rep_q05_min"], iv["rep_q50_min"], iv["rep_q50_max"], iv["rep_q95_max"]) == \
        (1.5, 2.5, 3.5, 4.5)
    assert (iv["band_lo"], iv["band_hi"]) == (1.5, 4.5)
    assert (iv["q05"], iv["q95"]) == (2.0, 4.0)                   # the pooled interval kept


def test_replicate_seeds_are_distinct_and_start_at_the_seed():
    s = RP.replicate_seeds(5, 4)
    assert s[0] == 5 and len(set(s)) == 4 and RP.replicate_seeds(5, 4) == s
    assert RP.replicate_seeds(6, 2)[1] != s[1]


# --------------------------------------------------------------------------------------------
# The auto budget on a synthetic forward model (no physics)
# --------------------------------------------------------------------------------------------

BATCH = 16
SYN = {"name": "syn", "backend": "native", "chunk_size": BATCH,
       "simulation": {"duration_s": 0.5},
       "space": {"mode": {"values": ["walk_off", "push"]}, "pitch_deg": {"range": [0.0, 10.0]},
                 "push_force_N": {"range": [50.0, 300.0]}}}       # the model ignores the force
#: the truth: a walk-off at pitch 3 deg (head at 0.3 m); a push lands at 0.5 m or beyond, D >= 16
OBS = Observation(positions={"head": {"x_m": 0.3, "sd_m": 0.05}})


def syn_results(params: pd.DataFrame, noise=None) -> pd.DataFrame:
    p = S.apply_mode_semantics(params).reset_index(drop=True)
    x = 0.1 * p["pitch_deg"].to_numpy(float) + np.where(p["mode"] == "push", 0.5, 0.0)
    if noise is not None:
        x = x + noise(len(x))
    df = pd.DataFrame({"sample_id": p["sample_id"].to_numpy()})
    for k in params.columns:
        if k != "sample_id":
            df[f"param.{k}"] = p[k].to_numpy()
    df["status"] = "ok"
    df["final.head.x_m"], df["final.head.y_m"], df["final.head.z_m"] = x, 0.0, 0.1
    df["final.label"] = "prone"
    return df


@pytest.fixture
def syn_engine(monkeypatch):
    calls = []

    def fake(engine, params, n_steps, batch):
        calls.append(len(params))
        assert batch == BATCH
        return syn_results(params)

    monkeypatch.setattr(S, "evaluate", fake)
    monkeypatch.setattr(S, "_engine", lambda cfg: None)
    return calls


def test_auto_budget_stops_when_the_known_answer_stops_moving(syn_engine):
    res = S.inverse_search(OBS, SYN, budget="auto", seed=3, nuisance=False, max_falls=4096)
    st = res.stopping
    assert st["rule"] == "auto" and st["reason"].startswith("converged")
    assert RP.AUTO_MIN_ROUNDS <= st["rounds"] and st["falls"] < 4096
    assert st["falls"] == len(res.all) == sum(res.record["inverse"]["round_sizes"])
    # one simulate call a round, every replicate's falls in it
    assert len(syn_engine) == st["rounds"]
    assert set(res.all["search.replicate"]) == {0, 1}
    reached = st["reached"]
    assert reached["top"] == "walk_off" and reached["max_deviation"] <= RP.AGREE
    hist = res.record["inverse"]["history"]
    assert hist[-2]["top_best_disc"] - hist[-1]["top_best_disc"] < RP.D_STALL
    assert max(res.mode_probabilities, key=res.mode_probabilities.get) == "walk_off"
    assert res.ranking["settled"] and res.ranking["replicates"] == 2
    # the true pitch is inside the answer's band
    iv = res.intervals.set_index(["parameter", "given_mode"]).loc[("pitch_deg", "walk_off")]
    assert iv["band_lo"] <= 3.0 <= iv["band_hi"]


def test_auto_budget_stops_at_its_caps_when_the_answer_keeps_moving(monkeypatch):
    """Noise of 5 m on a 5 cm sd: the replicates' mode probabilities never agree, and the
    search stops at its cap in falls, or its cap in wall time, and says it did not converge."""
    rng = np.random.default_rng(0)
    monkeypatch.setattr(S, "evaluate", lambda e, p, n, b: syn_results(
        p, noise=lambda k: rng.normal(0.0, 5.0, k)))
    monkeypatch.setattr(S, "_engine", lambda cfg: None)
    with pytest.warns(S.RankingWarning, match="the search has not converged"):
        res = S.inverse_search(OBS, SYN, budget="auto", seed=1, nuisance=False, max_falls=640,
                               replicates=4)
    st = res.stopping
    assert st["reason"].startswith("cap in falls") and "not converged" in st["reason"]
    assert st["falls"] <= 640 and len(res.all) == st["falls"]
    assert st["round_size"] == 4 * RP.AUTO_ROUND_FALLS
    res = S.inverse_search(OBS, SYN, budget="auto", seed=1, nuisance=False, max_wall_s=1e-9)
    assert res.stopping["reason"].startswith("cap in wall time")
    assert res.stopping["rounds"] == 1
    # a fixed budget stays possible, and its options exclude the auto rule's
    res = S.inverse_search(OBS, SYN, budget=64, seed=1, nuisance=False)
    assert res.stopping["rule"] == "fixed" and len(res.all) == 64
    with pytest.raises(ValueError, match=r"^max_falls: applies to budget = \"auto\" only"):
        S.inverse_search(OBS, SYN, budget=64, nuisance=False, max_falls=100)
    with pytest.raises(ValueError, match=r"^rounds: "):
        S.inverse_search(OBS, SYN, budget="auto", nuisance=False, rounds=3)
    with pytest.raises(ValueError, match=r"^budget: expected an integer >= 1 or \"auto\""):
        S.inverse_search(OBS, SYN, budget="lots", nuisance=False)
    with pytest.raises(ValueError, match=r"^replicates: 2 replicates of a grid"):
        S.inverse_search(OBS, SYN, budget=64, method="grid", nuisance=False, replicates=2)


# --------------------------------------------------------------------------------------------
# The engine cache key
# --------------------------------------------------------------------------------------------

def test_engine_cache_key_tells_tolerance_and_scheme_apart(monkeypatch):
    base = {"name": "k", "environment": {"platform_height_m": 1.0},
            "space": {"pitch_deg": {"range": [0.0, 5.0]}}}
    a = load_config(base)
    tol = load_config({**base, "simulation": {"tolerance_m": 1e-7}})
    fixed = load_config({**base, "simulation": {"scheme": "fixed", "dt_s": 1e-5}})
    other_prior = load_config({**base, "space": {"roll_deg": {"range": [0.0, 5.0]}}})
    keys = {scenario_key(c) for c in (a, tol, fixed)}
    assert len(keys) == 3
    assert scenario_key(other_prior) == scenario_key(a)        # the prior is not the scene
    built = []
    monkeypatch.setattr(S, "_SCENARIOS", {})
    monkeypatch.setattr(S.Engine, "of", classmethod(lambda cls, cfg: built.append(cfg) or
                                                    object()))
    e_a, e_tol, e_fixed = S._engine(a), S._engine(tol), S._engine(fixed)
    assert len(S._SCENARIOS) == 3 and len({id(e_a), id(e_tol), id(e_fixed)}) == 3
    assert S._engine(other_prior) is e_a and len(built) == 3
    assert [c.simulation.tolerance_m for c in built][:2] == [a.simulation.tolerance_m, 1e-7]
    assert built[2].simulation.scheme == "fixed"


# --------------------------------------------------------------------------------------------
# MJX and native replicates of a tiny case
# --------------------------------------------------------------------------------------------

#: the program of tests/test_scaleout.py's sweep (floor, 0.3 s, batches of 4, the default
#: subject and step), so that a run of the suite compiles it once (the persistent cache)
TINY = {"name": "tiny_backends", "backend": "native", "chunk_size": 4,
        "simulation": {"duration_s": 0.3},
        "space": {"mode": {"values": ["walk_off", "push"]}, "pitch_deg": {"range": [0.0, 8.0]},
                  "vx_mps": {"range": [0.0, 1.0]}, "push_force_N": {"range": [50.0, 300.0]},
                  "push_t0_s": 0.0, "push_duration_s": 0.2}}


def test_mjx_and_native_replicates_of_a_tiny_case_agree_within_their_spread():
    """The same candidates on both backends (two replicates of one seed, one MJX, one native,
    simulated in one call): the falls agree to float32's few mm over 0.3 s, and the two
    replicates' mode probabilities lie within the answer's band; the public option
    ``replicate_backends`` runs both and reports them."""
    cfg = S.search_config(load_config(TINY), False)
    n_steps = int(round(cfg.simulation.duration_s / cfg.simulation.dt_s))
    cfgs = {"mjx": load_config(cfg, ["backend=mjx"]), "native": cfg}
    strategy = make_strategy("sobol", SearchSpace({k: dict(v) for k, v in cfg.space.items()}),
                             budget=8)
    truth = pd.DataFrame([{"sample_id": 0, "mode": "push", "pitch_deg": 3.0, "vx_mps": 0.0,
                           "push_force_N": 200.0, "push_t0_s": 0.0, "push_duration_s": 0.2}])
    seen = S.evaluate(S._scenario(cfg), truth, n_steps, 4).iloc[0]
    obs = Observation.from_result(seen, landmarks=("head", "pelvis"), sd_m=0.1)

    def score(res):
        return pd.concat([res, S.discrepancy(res, obs)], axis=1)

    sim = S.Simulator(cfgs, ["mjx", "native"], n_steps, 4)
    loop = S.SearchLoop(strategy, [9, 9], S.FixedBudget([16]), score,
                        S._accept_rule({"posterior": "likelihood"})).run(sim)
    t = loop.tables[0]
    a, b = t[t["search.replicate"] == 0], t[t["search.replicate"] == 1]
    pd.testing.assert_frame_equal(a.filter(like="param.").reset_index(drop=True),
                                  b.filter(like="param.").reset_index(drop=True))
    for seg in ("head", "lower_torso"):
        for ax in "xyz":
            c = f"final.{seg}.{ax}_m"
            np.testing.assert_allclose(a[c].to_numpy(float), b[c].to_numpy(float), atol=0.01)
    reps = RP.replicate_answers(t, strategy.marginals, loop.states, ["walk_off", "push"],
                                LIKELIHOOD)
    lw = S._pooled_weights(t, strategy, loop.states)
    _, info = P.likelihood_posterior(t, lw)
    ev = RP.pool_modes(P.mode_evidence(t.assign(**{"search.log_weight": lw}),
                                       info["log_omega"], {"walk_off": 0.5, "push": 0.5},
                                       1.0).to_dict("records"), reps)
    for e in ev:
        for rep in reps:
            assert e["band_lo"] <= rep["mode_probabilities"][e["mode"]] <= e["band_hi"]
        assert e["replicate_max"] - e["replicate_min"] < 0.05     # same falls, other floats
    res = S.inverse_search(obs, TINY, budget=8, method="sobol", seed=9, nuisance=False,
                           replicate_backends=["mjx", "native"], batch_size=4)
    inv = res.record["inverse"]
    assert inv["replicate_backends"] == ["mjx", "native"] and inv["n_replicates"] == 2
    assert [r["backend"] for r in inv["replicates"]] == ["mjx", "native"]
    assert len(res.replicates) == 2 and res.record["platform"] == "cpu"


def test_cli_prints_the_replicates_the_bands_and_why_the_auto_budget_stopped(syn_engine,
                                                                            tmp_path, capsys):
    from fallsweep.cli import main
    case = tmp_path / "syn.toml"
    case.write_text('name = "syn"\n[inverse]\nbudget = 64\n'
                    '[sweep]\nbackend = "native"\nchunk_size = 16\n'
                    '[sweep.simulation]\nduration_s = 0.5\n'
                    '[sweep.space]\nmode = { values = ["walk_off", "push"] }\n'
                    'pitch_deg = { range = [0.0, 10.0] }\npush_force_N = { range = [50.0, 300.0] }\n'
                    '[observation.positions]\nhead = { x_m = 0.3, sd_m = 0.05 }\n')
    out = tmp_path / "out"
    assert main(["inverse", str(case), "--budget", "auto", "--max-falls", "1024", "--replicates",
                 "3", "--output-dir", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    saved = json.loads((out / "syn" / "inverse.json").read_text())
    inv = saved["record"]["inverse"]
    assert inv["n_replicates"] == 3 and inv["stopping"]["rule"] == "auto"
    assert inv["stopping"]["max_falls"] == 1024
    assert "mode probabilities (3 replicates pooled): " in printed
    lo, hi = inv["mode_spread"]["walk_off"]
    assert f"replicates {lo:.2f}-{hi:.2f}" in printed
    assert printed.count("seed ") >= 3 and "replicates (independent searches" in printed
    assert f"budget auto: {inv['stopping']['falls']} falls in {inv['stopping']['rounds']} " \
           f"rounds; stopped: {inv['stopping']['reason']}" in printed
    verdict = inv["ranking"]
    assert (("modes: " if verdict["settled"] else "WARNING: ") + verdict["message"]) in printed
    assert "band_lo" in printed and "band_hi" in printed           # the intervals' band
    # a fixed budget with the auto rule's cap is one line
    assert main(["inverse", str(case), "--max-falls", "100", "--output-dir", str(out),
                 "--quiet"]) == 2
    assert "max_falls: applies to budget = \"auto\" only" in capsys.readouterr().err
