"""The study's claims, read from one file, ``claims.yaml`` next to this module: the paper's, as the paper states them,
and this project's extensions, tagged as such; each names its env, its rows exactly (:mod:`torchrl_lp.study.rows`),
its test and the direction it claims. :func:`torchrl_lp.study.report.judge_claims` judges them on the published runs;
the report judges every claim of the file and nothing else."""

from __future__ import annotations

from dataclasses import dataclass
from datetime import datetime
from pathlib import Path

import yaml

from torchrl_lp.evaluation.significance import ALTERNATIVES
from torchrl_lp.study.rows import ROWS, known_rows

__all__ = ["CLAIMS_FILE", "METRICS", "SOURCES", "TESTS", "Claim", "ClaimSet", "load_claims"]

CLAIMS_FILE = Path(__file__).with_name("claims.yaml")
TESTS = ("permutation", "fisher_optimum", "every_seed_optimum")
METRICS = ("success", "risky_success_fraction")
SOURCES = ("paper", "extension")
PAIRED_TESTS = ("permutation", "fisher_optimum")  # the tests that compare a row with a baseline

CLAIM_KEYS_ERR = "{path}: claim {index} ({id}) has unknown keys {unknown} or lacks {missing}."
CLAIM_VALUE_ERR = "{path}: claim {id!r} has {key}={value!r}; choose one of {choices}."
CLAIM_ROW_ERR = "{path}: claim {id!r} names {key}={row!r}, not a row of env {env!r} (rows: {rows})."
CLAIM_BASELINE_ERR = "{path}: claim {id!r} uses test {test!r}, which {needs}."
CLAIM_DATE_ERR = "{path}: claim {id!r} has added={added!r}; write an ISO date-time in UTC, e.g. '2026-12-21T22:10Z'."
CLAIM_ID_ERR = "{path}: the claim id {id!r} is used {count} times; ids must be unique."
CLAIMS_HEADER_ERR = (
    "{path} must hold alpha (in (0, 1)), optimum_tolerance (>= 0) and a non-empty list 'claims', got {header}."
)


@dataclass(frozen=True)
class Claim:
    """One claim of ``claims.yaml`` (its header comment documents every field).

    Examples:
        >>> first = load_claims().claims[0]
        >>> first.env, first.source, first.row, first.baseline, first.test
        ('cliff', 'paper', 'ql_lp_gamma1.0_eps0.3_ep1000', 'ql_gamma1.0_eps0.3_ep1000', 'permutation')
    """

    id: str
    env: str
    source: str
    statement: str
    row: str
    test: str
    added: datetime
    baseline: str | None = None
    metric: str = "success"
    alternative: str = "greater"
    quote: str | None = None
    note: str | None = None

    @property
    def rows(self) -> tuple[str, ...]:
        """The rows the claim reads: its row, then its baseline where it has one."""
        return (self.row,) if self.baseline is None else (self.row, self.baseline)


@dataclass(frozen=True)
class ClaimSet:
    """The claims file: the family-wise level ``alpha`` of each env's tests, the distance to the exact optimum that
    counts as reaching it, and the claims in the file's order."""

    alpha: float
    optimum_tolerance: float
    claims: tuple[Claim, ...]


_REQUIRED = {"id", "env", "source", "statement", "row", "test", "added"}
_OPTIONAL = {"baseline", "metric", "alternative", "quote", "note"}


def _parse_added(path: Path, claim_id: str, added) -> datetime:
    try:
        parsed = datetime.fromisoformat(str(added).replace("Z", "+00:00"))
    except ValueError:
        parsed = None
    if parsed is None or parsed.tzinfo is None:
        raise ValueError(CLAIM_DATE_ERR.format(path=path, id=claim_id, added=added))
    return parsed


def _claim(path: Path, index: int, entry: dict) -> Claim:
    keys = set(entry) if isinstance(entry, dict) else set()
    claim_id = entry.get("id") if isinstance(entry, dict) else None
    if not _REQUIRED <= keys or keys - _REQUIRED - _OPTIONAL:
        raise ValueError(
            CLAIM_KEYS_ERR.format(
                path=path,
                index=index,
                id=claim_id,
                unknown=sorted(keys - _REQUIRED - _OPTIONAL),
                missing=sorted(_REQUIRED - keys),
            )
        )
    for key, choices in (
        ("env", tuple(ROWS)),
        ("source", SOURCES),
        ("test", TESTS),
        ("metric", METRICS),
        ("alternative", ALTERNATIVES),
    ):
        if key in entry and entry[key] not in choices:
            raise ValueError(CLAIM_VALUE_ERR.format(path=path, id=claim_id, key=key, value=entry[key], choices=choices))
    paired = entry["test"] in PAIRED_TESTS
    if paired != ("baseline" in entry):
        needs = "compares the row with a baseline: add 'baseline'" if paired else "judges one row: drop 'baseline'"
        raise ValueError(CLAIM_BASELINE_ERR.format(path=path, id=claim_id, test=entry["test"], needs=needs))
    rows = known_rows(entry["env"])
    for key in ("row", "baseline"):
        if key in entry and entry[key] not in rows:
            raise ValueError(
                CLAIM_ROW_ERR.format(path=path, id=claim_id, key=key, row=entry[key], env=entry["env"], rows=len(rows))
            )
    return Claim(**{**entry, "added": _parse_added(path, claim_id, entry["added"])})


def load_claims(path: str | Path = CLAIMS_FILE) -> ClaimSet:
    """The claims of ``path`` (default the study's ``claims.yaml``), checked: known envs, rows, tests, metrics and
    directions, a baseline exactly for the tests that compare two rows, unique ids, dates in UTC.

    Raises:
        ValueError: naming the file, the claim and the offending key or value.

    Examples:
        >>> claims = load_claims()
        >>> claims.alpha, claims.optimum_tolerance, sorted({c.env for c in claims.claims})
        (0.05, 0.01, ['cliff', 'doom', 'grasp'])
    """
    path = Path(path)
    header = yaml.safe_load(path.read_text())
    alpha = header.get("alpha") if isinstance(header, dict) else None
    tolerance = header.get("optimum_tolerance") if isinstance(header, dict) else None
    entries = header.get("claims") if isinstance(header, dict) else None
    if (
        not isinstance(alpha, float)
        or not 0 < alpha < 1
        or not isinstance(tolerance, (int, float))
        or isinstance(tolerance, bool)
        or not tolerance >= 0
        or not isinstance(entries, list)
        or not entries
    ):
        shown = {k: v for k, v in header.items() if k != "claims"} if isinstance(header, dict) else header
        raise ValueError(CLAIMS_HEADER_ERR.format(path=path, header=shown))
    claims = tuple(_claim(path, i, entry) for i, entry in enumerate(entries))
    ids = [c.id for c in claims]
    for claim_id in ids:
        if ids.count(claim_id) > 1:
            raise ValueError(CLAIM_ID_ERR.format(path=path, id=claim_id, count=ids.count(claim_id)))
    return ClaimSet(alpha=alpha, optimum_tolerance=float(tolerance), claims=claims)
