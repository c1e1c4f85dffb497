"""
The one check of the names we put into the ROS graph: experiment names and namespaces (issue 11).

A namespace is what rcl accepts for ``__ns`` (rmw_validate_namespace) and leaves room for our longest topic
and service names under it: tokens of ASCII letters, digits and ``_``, none starting with a digit, separated
by single ``/`` (a leading or trailing ``/`` is ignored), at most MAX_NAMESPACE_LENGTH characters. The same
rule is applied by every command that takes a namespace (run, record, replay, analyze) before anything starts.
"""
from __future__ import annotations

import re

MAX_NAMESPACE_LENGTH = 100
_TOKEN = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")


def hardware_id(namespace: str) -> str:
    """Return the diagnostics hardware_id of every node of the loop in ``namespace``: the reactor they serve."""
    return f"reactor_sim:{namespace}"


def status_node(name: str, namespace: str) -> str | None:
    """
    Return the node of the loop in ``namespace`` a diagnostics status named ``name`` is from, else None.

    ``name`` is a fully qualified node name; ``namespace`` '' or '/' is the root.
    """
    prefix = "/" + namespace.strip("/") + "/" if namespace.strip("/") else "/"
    node = name[len(prefix):] if name.startswith(prefix) else ""
    return node if node and "/" not in node else None


def namespace_error(namespace: str) -> str | None:
    """Why ``namespace`` is not usable as a graph namespace, or None when it is."""
    if not isinstance(namespace, str):
        return f"expected a string, got {type(namespace).__name__}"
    text = namespace.strip("/") if namespace != "/" else ""
    if len(text) > MAX_NAMESPACE_LENGTH:
        return f"{len(text)} characters, at most {MAX_NAMESPACE_LENGTH}"
    if not text:
        return None
    for token in text.split("/"):
        if not token:
            return "empty token ('//')"
        if not _TOKEN.match(token):
            if token[0].isdigit():
                return f"token {token!r} starts with a digit"
            return f"token {token!r} has a character other than ASCII letters, digits and _"
    return None
