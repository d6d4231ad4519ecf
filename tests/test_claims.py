"""The claims file and the verdicts: every claim of ``claims.yaml`` names known rows and a test; the verdicts follow
the stated rule (holds, refuted, not shown, no test) with Holm's correction per env; bad claims and run files that
lack what a claim needs are named, and the report is then not written at all."""

import json
from pathlib import Path

import pytest
import yaml

from torchrl_lp.evaluation import holm_adjust, permutation_test
from torchrl_lp.study.claims import CLAIMS_FILE, ClaimSet, load_claims
from torchrl_lp.study.report import judge_claims, write_report

ROOT = Path(__file__).resolve().parents[1]


def test_every_claim_names_published_rows_and_the_paper_and_extensions_are_tagged():
    claims = load_claims()
    assert len({c.id for c in claims.claims}) == len(claims.claims)
    for claim in claims.claims:
        for row in claim.rows:
            assert list((ROOT / "docs" / "runs" / claim.env / row).glob("seed*.json")), (claim.id, row)
        assert claim.source in ("paper", "extension") and (claim.source == "extension" or claim.quote), claim.id
    greedy = [c for c in claims.claims if "greedy" in c.row]
    assert greedy and all(c.source == "extension" for c in greedy), "the greedy-loop variant is this project's"
    assert {c.row for c in claims.claims if c.test == "every_seed_optimum" and c.env == "cliff"} >= {
        "ql_lp_gamma1.0_eps0.3_ep1000",
        "mc_lp_gamma1.0_eps0.3_ep10000",
    }


def write_claims(tmp_path, **change):
    entry = {
        "id": "x",
        "env": "doom",
        "source": "paper",
        "statement": "MC-LP beats MC",
        "row": "mc_lp_gamma1.0",
        "baseline": "mc_gamma1.0",
        "test": "permutation",
        "added": "2026-12-21T21:32Z",
    }
    entry.update(change)
    entry = {k: v for k, v in entry.items() if v is not None}
    path = tmp_path / "claims.yaml"
    path.write_text(yaml.safe_dump({"alpha": 0.05, "optimum_tolerance": 0.01, "claims": [entry]}))
    return path


@pytest.mark.parametrize(
    "change, message",
    [
        ({"row": "mc_lp_gamma0.5"}, r"names row='mc_lp_gamma0.5', not a row of env 'doom'"),
        ({"env": "mars"}, r"has env='mars'; choose one of \('cliff', 'doom', 'grasp'\)"),
        ({"test": "t_test"}, r"has test='t_test'; choose one of"),
        ({"metric": "reward"}, r"has metric='reward'"),
        ({"alternative": "two-sided"}, r"has alternative='two-sided'"),
        ({"baseline": None}, r"uses test 'permutation', which compares the row with a baseline: add 'baseline'"),
        ({"test": "every_seed_optimum"}, r"uses test 'every_seed_optimum', which judges one row: drop 'baseline'"),
        ({"added": "yesterday"}, r"has added='yesterday'; write an ISO date-time in UTC"),
        ({"added": "2026-12-21T22:10"}, r"write an ISO date-time in UTC"),  # no time zone
        ({"stated_by": "me"}, r"has unknown keys \['stated_by'\]"),
        ({"statement": None}, r"or lacks \['statement'\]"),
    ],
)
def test_a_bad_claim_is_named(tmp_path, change, message):
    with pytest.raises(ValueError, match=message):
        load_claims(write_claims(tmp_path, **change))


def test_a_bad_header_and_a_repeated_id_are_named(tmp_path):
    path = tmp_path / "claims.yaml"
    path.write_text(yaml.safe_dump({"alpha": 5, "optimum_tolerance": 0.01, "claims": []}))
    with pytest.raises(ValueError, match=r"must hold alpha \(in \(0, 1\)\).*got \{'alpha': 5"):
        load_claims(path)
    entries = yaml.safe_load(CLAIMS_FILE.read_text())
    entries["claims"].append(entries["claims"][0])
    path.write_text(yaml.safe_dump(entries))
    with pytest.raises(ValueError, match=r"the claim id 'cliff-qllp-vs-ql-ep1000' is used 2 times"):
        load_claims(path)


def runs_of(row, values, *, env="doom", lengths=None, **keys):
    return [
        {
            "env": env,
            "row": row,
            "seed": seed,
            "success_rate": value,
            "mean_episode_length": 20.0 + seed if lengths is None else lengths[seed],
            **keys,
        }
        for seed, value in enumerate(values)
    ]


def claim_set(*changes, tmp_path):
    claims = [load_claims(write_claims(tmp_path, **change)).claims[0] for change in changes]
    return ClaimSet(alpha=0.05, optimum_tolerance=0.01, claims=tuple(claims))


@pytest.mark.parametrize(
    "lp, mc, verdict",
    [
        ([0.9] * 5, [0.5] * 5, "holds"),  # 1 of 252 labellings: p = 0.004
        ([0.5] * 5, [0.9] * 5, "refuted"),
        ([0.9, 0.5, 0.9, 0.5, 0.7], [0.5, 0.9, 0.6, 0.8, 0.7], "not shown"),
        ([0.7] * 5, [0.7] * 5, "no test"),  # nothing to tell apart
    ],
)
def test_verdicts_follow_the_stated_rule(tmp_path, lp, mc, verdict):
    runs = runs_of("mc_lp_gamma1.0", lp) + runs_of("mc_gamma1.0", mc, lengths=[30.0] * 5)
    assert judge_claims(claim_set({}, tmp_path=tmp_path), runs)[0]["verdict"] == verdict


def test_rows_that_learned_the_same_behaviour_on_every_seed_have_no_test(tmp_path):
    values = [0.697, 0.667, 0.686, 0.658, 0.675]  # the doom study: the same policy on the same seeded episodes
    same = runs_of("mc_lp_gamma1.0", values) + runs_of("mc_gamma1.0", values)
    judged = judge_claims(claim_set({}, tmp_path=tmp_path), same)[0]
    assert judged["verdict"] == "no test" and judged["p"] is None
    other_lengths = runs_of("mc_lp_gamma1.0", values) + runs_of("mc_gamma1.0", values, lengths=[40.0] * 5)
    assert judge_claims(claim_set({}, tmp_path=tmp_path), other_lengths)[0]["verdict"] == "not shown"


def test_holm_corrects_over_the_claims_of_one_env(tmp_path):
    # p = 1/252 for each: alone it holds; with 15 claims of the env, 15 * 0.004 = 0.06 > 0.05
    runs = runs_of("mc_lp_gamma1.0", [0.9] * 5) + runs_of("mc_gamma1.0", [0.5] * 5, lengths=[30.0] * 5)
    family = claim_set(*({"id": f"c{i}"} for i in range(15)), tmp_path=tmp_path)
    judged = judge_claims(family, runs)
    p = permutation_test([0.9] * 5, [0.5] * 5)
    assert all(j["p"] == p and j["p_holm"] == holm_adjust([p] * 15)[0] for j in judged)
    assert {j["verdict"] for j in judged} == {"not shown"}
    assert judge_claims(claim_set({"id": "c0"}, tmp_path=tmp_path), runs)[0]["verdict"] == "holds"


def test_reaching_the_optimum_needs_every_seed_and_uses_the_worst_case_tie_break(tmp_path):
    claims = claim_set(
        {"env": "cliff", "row": "ql_lp_gamma1.0_eps0.3_ep1000", "baseline": None, "test": "every_seed_optimum"},
        tmp_path=tmp_path,
    )

    def runs(worst):
        return [
            {
                "env": "cliff",
                "row": "ql_lp_gamma1.0_eps0.3_ep1000",
                "seed": s,
                "success_rate": 1.0,
                "exact_greedy_success": 1.0,
                "exact_greedy_success_best": 1.0,
                "exact_greedy_success_worst": w,
                "optimal_success_rate": 1.0,
            }
            for s, w in enumerate(worst)
        ]

    assert judge_claims(claims, runs([1.0, 0.995, 1.0]))[0]["verdict"] == "holds"
    judged = judge_claims(claims, runs([1.0, 0.0, 1.0]))[0]  # lowest index says 1.0; a tie-break says 0.0
    assert judged["verdict"] == "refuted" and "1 fragile" in judged["figures"]


def test_a_run_without_what_a_claim_needs_stops_the_report_before_any_page(tmp_path):
    runs_root = tmp_path / "runs"
    for run in runs_of("mc_lp_gamma1.0", [0.9] * 5) + runs_of("mc_gamma1.0", [0.5] * 5):
        path = runs_root / run["env"] / run["row"] / f"seed{run['seed']}.json"
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(json.dumps({k: v for k, v in run.items() if k not in ("env", "row")}))
    route = claim_set({"metric": "risky_success_fraction", "alternative": "less"}, tmp_path=tmp_path)
    docs = tmp_path / "docs"
    with pytest.raises(ValueError, match=r"runs/doom/mc_lp_gamma1.0/seed0.json lacks 'risky_success_fraction'"):
        write_report([runs_root], docs, claims=route, figures=False)
    assert not docs.exists(), "no page is written when a claim cannot be judged"
    exact = json.loads((runs_root / "doom" / "mc_gamma1.0" / "seed3.json").read_text())
    (runs_root / "doom" / "mc_gamma1.0" / "seed3.json").write_text(json.dumps({**exact, "exact_greedy_success": 0.5}))
    with pytest.raises(ValueError, match=r"seed3.json has an exact greedy success but no exact_greedy_success_worst"):
        write_report([runs_root], docs, claims=claim_set({}, tmp_path=tmp_path), figures=False)
    assert not docs.exists()
