"""The responsibility domain's error: :class:`CaseError`, a case or criterion that cannot be used.

Its own module, so that the case (:mod:`~counterfault.responsibility.case`) and the success
criteria (:mod:`~counterfault.responsibility.criteria`), which the case holds, both raise it
without importing each other.
"""

from __future__ import annotations


class CaseError(ValueError):
    """A case that cannot be analysed; the message names the field (``removals[1][0]: ...``)."""
