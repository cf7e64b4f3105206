"""Time budgets of long requests: a deadline the work checks at its natural steps.

Work in the thread pool cannot be killed from outside; it is abandoned cooperatively. A
request that may run long (an image stack: decoding page by page, estimating tile by tile)
runs inside `time_budget(seconds, setting)`, and its loops call `check_time()` at each
step. Past the deadline `check_time` raises `TimeBudgetExceeded` (a 413 problem naming the
setting): the work stops, its arrays are released as the exception unwinds, and the
client is told how to make the request smaller.

Offers:

- `time_budget(seconds, setting)`: context manager that sets the deadline of the current
  context (a `contextvars.ContextVar`, so each request and thread has its own).
- `check_time()`: raise `TimeBudgetExceeded` once the deadline of the context has passed
  (no-op outside a budget; one clock read otherwise).
- `TimeBudgetExceeded`: the problem.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager
from contextvars import ContextVar
from dataclasses import dataclass

from service.errors import PayloadTooLarge

__all__ = ["TimeBudgetExceeded", "check_time", "time_budget"]


@dataclass(frozen=True)
class _Budget:
    deadline: float
    seconds: float
    setting: str


_budget: ContextVar[_Budget | None] = ContextVar("brdf_time_budget", default=None)


class TimeBudgetExceeded(PayloadTooLarge):
    """The work of a request ran past its time budget (413, naming the setting)."""

    slug = "time-budget-exceeded"
    title = "Time budget exceeded"


@contextmanager
def time_budget(seconds: float, setting: str) -> Iterator[None]:
    """Give the work inside the block ``seconds`` of wall time.

    Parameters
    ----------
    seconds : float
        The budget.
    setting : str
        The settings field that configures it (named in the problem).
    """
    token = _budget.set(_Budget(time.monotonic() + seconds, seconds, setting))
    try:
        yield
    finally:
        _budget.reset(token)


def check_time() -> None:
    """Raise `TimeBudgetExceeded` if the current budget has run out.

    Raises
    ------
    TimeBudgetExceeded
        After the deadline of the enclosing `time_budget`.
    """
    budget = _budget.get()
    if budget is None or time.monotonic() <= budget.deadline:
        return
    raise TimeBudgetExceeded(
        f"the request ran past its time budget of {budget.seconds:g} s (setting "
        f"{budget.setting}, env BRDF_{budget.setting.upper()}) and was abandoned; send "
        "smaller images (crops) or fewer outputs per request",
        limit=int(budget.seconds),
        setting=budget.setting,
    )
