"""Trigger services (``std_srvs/Trigger``) of the nodes: ``~/start``, ``~/finish``,
``~/ready``."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any


def serve_trigger(node: Any, name: str, act: Callable[[], str]) -> Any:
    """Offer ``name`` on ``node``: each call runs ``act`` and answers success with the
    message it returns."""
    return serve_check(node, name, lambda: (True, act()))


def serve_check(node: Any, name: str, check: Callable[[], tuple[bool, str]]) -> Any:
    """Offer ``name`` on ``node``: each call answers what ``check`` returns, (success,
    message), at once (a caller that needs success asks again)."""
    from std_srvs.srv import Trigger

    def on_call(_request: Any, response: Any) -> Any:
        response.success, response.message = check()
        return response

    return node.create_service(Trigger, name, on_call)
