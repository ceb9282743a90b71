"""What one direction of a link suffers: loss, burst loss, reordering, duplication, delay, outages.

A pydantic model because it is a boundary: it is built from command-line flags (or a test's
keywords) and a bad value must be refused with the field, the value and the reason before any
socket is opened.  Probabilities are per datagram; times are wall seconds, since a radio link
knows nothing of an emulator's ``--speedup``.
"""

from __future__ import annotations

from pydantic import BaseModel, ConfigDict, Field, model_validator


class Burst(BaseModel):
    """Gilbert-Elliott burst loss: a two-state Markov chain, re-drawn once per datagram.

    In the good state a datagram is lost with ``loss_good``, in the bad state with ``loss_bad``;
    ``p`` is the chance of going good -> bad, ``r`` bad -> good.  The mean burst lasts ``1/r``
    datagrams and the long-run loss is ``(r loss_good + p loss_bad) / (p + r)``.
    """

    model_config = ConfigDict(extra="forbid", frozen=True)

    p: float = Field(ge=0.0, le=1.0, description="P(good -> bad) per datagram")
    r: float = Field(gt=0.0, le=1.0, description="P(bad -> good) per datagram")
    loss_good: float = Field(0.0, ge=0.0, le=1.0)
    loss_bad: float = Field(1.0, ge=0.0, le=1.0)

    @property
    def mean_loss(self) -> float:
        return (self.r * self.loss_good + self.p * self.loss_bad) / (self.p + self.r)


class Outage(BaseModel):
    """Nothing passes from ``start_s`` for ``duration_s`` (seconds since the proxy started)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    start_s: float = Field(ge=0.0, allow_inf_nan=False)
    duration_s: float = Field(gt=0.0, allow_inf_nan=False)

    @property
    def end_s(self) -> float:
        return self.start_s + self.duration_s

    def covers(self, t: float) -> bool:
        return self.start_s <= t < self.end_s


class Impairment(BaseModel):
    """Everything one direction of the link does to the datagrams crossing it."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    loss: float = Field(0.0, ge=0.0, le=1.0, description="independent loss per datagram")
    burst: Burst | None = Field(None, description="Gilbert-Elliott burst loss on top of `loss`")
    reorder: float = Field(
        0.0, ge=0.0, le=1.0, description="share of datagrams held back so later ones overtake"
    )
    reorder_gap_s: float = Field(
        0.1, gt=0.0, le=60.0, description="how long a reordered datagram is held back"
    )
    duplicate: float = Field(0.0, ge=0.0, le=1.0, description="share of datagrams delivered twice")
    delay_s: float = Field(0.0, ge=0.0, le=60.0, description="mean one-way delay")
    jitter_s: float = Field(0.0, ge=0.0, le=60.0, description="delay spread: uniform in delay +- jitter")
    outages: tuple[Outage, ...] = Field((), description="scheduled total outages")

    @model_validator(mode="after")
    def _jitter_within_delay(self) -> Impairment:
        if self.jitter_s > self.delay_s:
            raise ValueError(
                f"jitter {self.jitter_s * 1e3:g} ms is larger than the delay {self.delay_s * 1e3:g} ms "
                "(a datagram cannot leave before it arrived)"
            )
        return self

    @property
    def perfect(self) -> bool:
        return self == Impairment()


def parse_burst(text: str) -> Burst:
    """``P:R[:LOSS_GOOD:LOSS_BAD]`` -> :class:`Burst` (ValueError names what is wrong)."""
    parts = text.split(":")
    if len(parts) not in (2, 4):
        raise ValueError(f"{text!r}: expected P:R or P:R:LOSS_GOOD:LOSS_BAD (probabilities)")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        raise ValueError(f"{text!r}: not numbers") from None
    names = ("p", "r", "loss_good", "loss_bad")
    return Burst(**dict(zip(names, values)))


def parse_outage(text: str) -> Outage:
    """``START:DURATION`` in seconds since the proxy started -> :class:`Outage`."""
    start, sep, duration = text.partition(":")
    if not sep:
        raise ValueError(f"{text!r}: expected START:DURATION (seconds)")
    try:
        return Outage(start_s=float(start), duration_s=float(duration))
    except ValueError as exc:
        if "validation error" in str(exc):
            raise
        raise ValueError(f"{text!r}: not numbers") from None
