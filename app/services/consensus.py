"""Review policy and consensus: what the verdicts on a detection add up to.

The **review policy** of a dataset (:class:`Policy`, default :data:`DEFAULT_POLICY`) says how
many independent verdicts make a consensus (``required_verdicts``, default 2) and which
detections must be reviewed at all: every one over the spec and every one rejected near the
acceptance boundary (by default), or all of them (``review_all``). For the others an automatic
acceptance that no reviewer contradicted is enough (``auto_accept_suffices``).

The **consensus** of a detection, stored in ``detection.consensus`` and recomputed whenever a
verdict, an adjudication or the policy changes (:func:`recompute_consensus`, which also keeps
``detection.verdict_count``, the number of current verdicts the review queue filters on, and
``detection.queued``, whether it still needs verdicts: :func:`needs_verdicts`). With
``n`` the number of current verdicts (one per reviewer, carried-over ones included), ``f`` of them
``found`` and ``x`` ``not_found``, and ``k`` the policy's required number:

``adjudicated_found`` / ``adjudicated_not_found``
    a lead settled it and no reviewer changed a verdict since (this wins over the rest);
``unreviewed``
    ``n == 0``;
``disputed``
    ``f >= 1`` and ``x >= 1``: at least one reviewer says found and one says not found;
``pending``
    ``0 < n < k`` without a dispute: more verdicts are needed;
``agreed_found`` / ``agreed_not_found``
    ``n >= k`` and at least ``k`` verdicts say found (not found) and none says the opposite
    (any others are ``unsure``);
``unsure``
    ``n >= k``, no dispute, but fewer than ``k`` decisive verdicts: all unsure, or e.g.
    found + unsure. Like a dispute, it goes to the lead.
"""

from __future__ import annotations

from collections import Counter, defaultdict
from collections.abc import Callable, Iterable, Sequence
from dataclasses import asdict, dataclass
from typing import Any, cast

from sqlalchemy import (
    ColumnElement,
    Connection,
    Table,
    and_,
    case,
    false,
    func,
    literal,
    or_,
    select,
    true,
    update,
)
from sqlalchemy.orm import Session

from app.models import Adjudication, Detection, Pose, Review, ReviewPolicy, User, utcnow
from app.services.audit import record_event, sees_all

__all__ = [
    "CONSENSUS_STATES",
    "DEFAULT_POLICY",
    "SETTLED_STATES",
    "TO_ADJUDICATE",
    "Policy",
    "consensus_state",
    "needs_verdicts",
    "policies",
    "policy_of",
    "policy_requires",
    "recompute_consensus",
    "recompute_dataset",
    "refresh_queued",
    "set_policy",
    "visible_consensus",
]

CONSENSUS_STATES = (
    "unreviewed",
    "pending",
    "agreed_found",
    "agreed_not_found",
    "unsure",
    "disputed",
    "adjudicated_found",
    "adjudicated_not_found",
)
TO_ADJUDICATE = ("disputed", "unsure")
SETTLED_STATES = ("agreed_found", "agreed_not_found", "adjudicated_found", "adjudicated_not_found")
_ADJUDICATED = ("adjudicated_found", "adjudicated_not_found")
_CHUNK = 500


@dataclass(frozen=True)
class Policy:
    """A dataset's review policy (module docstring)."""

    required_verdicts: int = 2
    review_over_spec: bool = True
    review_near_boundary: bool = True
    review_all: bool = False
    auto_accept_suffices: bool = True

    def __post_init__(self) -> None:
        if not 1 <= self.required_verdicts <= 10:
            raise ValueError(
                f"required_verdicts must be between 1 and 10, got {self.required_verdicts!r}"
            )

    def as_dict(self) -> dict[str, int | bool]:
        return asdict(self)


DEFAULT_POLICY = Policy()


def consensus_state(verdicts: Sequence[str], *, required: int, adjudicated: str | None) -> str:
    """The consensus of a detection's current verdicts (module docstring).

    Not the paper's majority (:func:`kvres_core.review.scoring.consensus`, which the scoring
    tables use): here one dissent makes a dispute for a lead to settle, and the review policy
    says how many verdicts agree.

    >>> consensus_state(["found", "not_found"], required=2, adjudicated=None)
    'disputed'
    >>> consensus_state(["found", "unsure"], required=2, adjudicated=None)
    'unsure'
    """
    if adjudicated is not None:
        return f"adjudicated_{adjudicated}"
    counts = Counter(verdicts)
    n, found, not_found = len(verdicts), counts["found"], counts["not_found"]
    if n == 0:
        return "unreviewed"
    if found and not_found:
        return "disputed"
    if n < required:
        return "pending"
    if found >= required:
        return "agreed_found"
    if not_found >= required:
        return "agreed_not_found"
    return "unsure"


def policy_requires(policy: Policy, *, over_spec: bool, near_boundary: bool) -> bool:
    """Whether the policy says a detection must be reviewed."""
    return (
        policy.review_all
        or (policy.review_over_spec and over_spec)
        or (policy.review_near_boundary and near_boundary)
    )


def _policy(row: ReviewPolicy | None) -> Policy:
    if row is None:
        return DEFAULT_POLICY
    return Policy(
        required_verdicts=row.required_verdicts,
        review_over_spec=row.review_over_spec,
        review_near_boundary=row.review_near_boundary,
        review_all=row.review_all,
        auto_accept_suffices=row.auto_accept_suffices,
    )


def policy_of(*, session: Session, dataset_id: int) -> Policy:
    """The dataset's policy (the default when none was set)."""
    return _policy(session.get(ReviewPolicy, dataset_id))


def policies(*, session: Session, dataset_ids: Iterable[int]) -> dict[int, Policy]:
    """The policies of the datasets, by id."""
    ids = set(dataset_ids)
    rows = {r.dataset_id: r for r in session.scalars(select(ReviewPolicy))} if ids else {}
    return {i: _policy(rows.get(i)) for i in ids}


def set_policy(*, session: Session, dataset_id: int, policy: Policy, user: User) -> Policy:
    """Store the dataset's policy, record it in the history, recompute every consensus."""
    row = session.get(ReviewPolicy, dataset_id)
    before = _policy(row)
    if row is None:
        row = ReviewPolicy(dataset_id=dataset_id)
        session.add(row)
    for name, value in policy.as_dict().items():
        setattr(row, name, value)
    row.updated_by_id = user.id
    row.updated_at = utcnow()
    session.flush()
    record_event(
        session=session,
        user=user,
        action="policy",
        dataset_id=dataset_id,
        detail={"before": before.as_dict(), "after": policy.as_dict()},
    )
    recompute_dataset(session=session, dataset_id=dataset_id)
    return policy


def recompute_consensus(*, session: Session, detection_ids: Iterable[int]) -> dict[int, str]:
    """Recompute and store the consensus of the detections; returns the new states."""
    ids = sorted(set(detection_ids))
    out: dict[int, str] = {}
    for start in range(0, len(ids), _CHUNK):
        out.update(_recompute_chunk(session, ids[start : start + _CHUNK]))
    return out


def _recompute_chunk(session: Session, ids: list[int]) -> dict[int, str]:
    rows = list(
        session.execute(
            select(Detection.id, Detection.consensus, Detection.verdict_count, Pose.dataset_id)
            .join(Pose, Pose.id == Detection.pose_id)
            .where(Detection.id.in_(ids))
        )
    )
    verdicts: dict[int, list[str]] = defaultdict(list)
    for detection_id, verdict in session.execute(
        select(Review.detection_id, Review.verdict).where(Review.detection_id.in_(ids))
    ):
        verdicts[detection_id].append(verdict)
    adjudicated: dict[int, str] = {
        detection_id: verdict
        for detection_id, verdict in session.execute(
            select(Adjudication.detection_id, Adjudication.verdict).where(
                Adjudication.detection_id.in_(ids), Adjudication.active
            )
        )
    }
    by_dataset = policies(session=session, dataset_ids={d for _, _, _, d in rows})
    out: dict[int, str] = {}
    changed: dict[str, list[int]] = defaultdict(list)
    counted: dict[int, list[int]] = defaultdict(list)
    for detection_id, stored, stored_count, dataset_id in rows:
        current = verdicts.get(detection_id, [])
        state = consensus_state(
            current,
            required=by_dataset[dataset_id].required_verdicts,
            adjudicated=adjudicated.get(detection_id),
        )
        if stored != state:
            changed[state].append(detection_id)
        if stored_count != len(current):
            counted[len(current)].append(detection_id)
        out[detection_id] = state
    # ORM-enabled UPDATEs: loaded Detection objects get the new values too.
    for state, changed_ids in changed.items():
        session.execute(
            update(Detection).where(Detection.id.in_(changed_ids)).values(consensus=state)
        )
    for count, counted_ids in counted.items():
        session.execute(
            update(Detection).where(Detection.id.in_(counted_ids)).values(verdict_count=count)
        )
    refresh_queued(session, _DETECTIONS.c.id.in_(ids))
    return out


def recompute_dataset(*, session: Session, dataset_id: int) -> dict[int, str]:
    """Recompute the consensus of every detection of a dataset."""
    ids = session.scalars(
        select(Detection.id)
        .join(Pose, Pose.id == Detection.pose_id)
        .where(Pose.dataset_id == dataset_id)
    )
    return recompute_consensus(session=session, detection_ids=list(ids))


def needs_verdicts(policy: Callable[[str], ColumnElement[Any]]) -> ColumnElement[bool]:
    """Whether a detection still needs verdicts under its dataset's review policy, in SQL.

    ``policy(name)`` is the SQL value of the policy's field ``name`` for the detection's dataset
    (the default policy's where the dataset has none). Not settled by a lead, fewer verdicts
    than required, and begun, or to be reviewed by the policy: all, over the spec (tier 0) or
    rejected near the boundary.
    """
    return and_(
        Detection.consensus.not_in(_ADJUDICATED),
        Detection.verdict_count < policy("required_verdicts"),
        or_(
            Detection.verdict_count > 0,
            policy("review_all"),
            and_(policy("review_over_spec"), Detection.suspicion_tier == 0),
            and_(policy("review_near_boundary"), Detection.near_boundary),
        ),
    )


def _default(name: str) -> ColumnElement[Any]:
    value = getattr(DEFAULT_POLICY, name)
    if isinstance(value, bool):
        return true() if value else false()
    return literal(value)


_DETECTIONS = cast(Table, Detection.__table__)


def _stored_policy(name: str) -> ColumnElement[Any]:
    """The policy's field for the detection being updated (a correlated subquery)."""
    stored = (
        select(getattr(ReviewPolicy, name))
        .join(Pose, Pose.dataset_id == ReviewPolicy.dataset_id)
        .where(Pose.id == _DETECTIONS.c.pose_id)
        .correlate(_DETECTIONS)
    )
    return func.coalesce(stored.scalar_subquery(), _default(name))


def refresh_queued(connection: Connection | Session, where: ColumnElement[bool]) -> None:
    """Store :func:`needs_verdicts` in ``detection.queued`` for the detections ``where`` selects.

    Called wherever what it reads changes: a detection's rank (:mod:`app.services.suspicion`),
    its verdicts, consensus or its dataset's policy (:func:`recompute_consensus`). The queue's
    length is counted from it (:mod:`app.services.detections`).
    """
    needed = case((needs_verdicts(_stored_policy), True), else_=False)
    connection.execute(
        update(_DETECTIONS)
        .where(where)
        .values(queued=needed)
        .execution_options(synchronize_session=False)
    )


def visible_consensus(state: str, *, user: User, judged: bool) -> str:
    """The state as ``user`` may see it: ``hidden`` for a reviewer who has not judged a
    detection others have (blind mode)."""
    if state == "unreviewed" or judged or sees_all(user):
        return state
    return "hidden"
