"""What the app refuses before any handler runs (the threat model is
docs/app.md): a foreign Host header (DNS rebinding), a cross-site write
(Origin, Sec-Fetch-Site, the per-session token), a body announced past its
limit, and more jobs than the two cores can run."""

from __future__ import annotations

import ipaddress
import time
from collections.abc import Mapping

# Why 2: the machine has two cores; a third job only slows the others down
MAX_RUNNING_JOBS = 2
# finished jobs kept for the page to poll (the oldest go first)
MAX_FINISHED_JOBS = 16
TOKEN_HEADER = "X-Catamap-Token"
LOCAL_NAMES = ("localhost", "127.0.0.1", "[::1]", "::1")


class Refused(Exception):
    """A request refused before its handler; ``status`` is the HTTP status."""

    def __init__(self, status: int, message: str):
        super().__init__(message)
        self.status = status


def allowed_hosts(bound: str, port: int, hostname: str = "") -> frozenset[str]:
    """The Host header values the server answers: the local names and the
    bound address, with the port.  A server bound to every interface also
    answers its host name and IP literals (a rebinding attack needs a
    domain name it controls, never an IP literal).

    Parameters
    ----------
    bound : str
        The address given to bind ('' or 0.0.0.0 for every interface).
    port : int
        The port actually bound.
    hostname : str
        This machine's name (socket.gethostname()).

    Returns
    -------
    frozenset of ``host:port`` strings, lower case; ``*ip*`` marks "any IP literal".
    """
    names = set(LOCAL_NAMES)
    if bound and bound not in ("0.0.0.0", "::"):
        names.add(bound if ":" not in bound else f"[{bound}]")
    else:
        names |= {hostname, "*ip*"}
    return frozenset(f"{n.lower()}:{port}" for n in names if n)


def _host_ok(host: str, allowed: frozenset[str]) -> bool:
    host = host.strip().lower()
    if host in allowed:
        return True
    if any(a.startswith("*ip*:") for a in allowed):
        name, _, port = host.rpartition(":")
        try:
            ipaddress.ip_address(name.strip("[]"))
        except ValueError:
            return False
        return f"*ip*:{port}" in allowed
    return False


def check_request(headers: Mapping[str, str], method: str, allowed: frozenset[str], token: str) -> None:
    """Refuse a request that is not from the tool's own page.

    Parameters
    ----------
    headers : mapping
        The request headers.
    method : str
        ``GET`` or ``POST`` (HEAD is served as GET).
    allowed : frozenset
        From :func:`allowed_hosts`.
    token : str
        The session token every POST must carry in :data:`TOKEN_HEADER`.

    Raises
    ------
    Refused
        403 for a foreign Host, Origin or Sec-Fetch-Site, or a missing or wrong token.
    """
    host = headers.get("Host") or ""
    if not _host_ok(host, allowed):
        raise Refused(403, f"Host {host!r}: refused; this tool answers only its own address")
    origin = headers.get("Origin")
    if origin is not None and (origin == "null" or not _host_ok(origin.split("://", 1)[-1], allowed)
                               or not origin.startswith("http://")):
        raise Refused(403, f"Origin {origin!r}: refused; only the tool's own page may send requests")
    site = headers.get("Sec-Fetch-Site")
    if site is not None and site not in ("same-origin", "none"):
        raise Refused(403, f"Sec-Fetch-Site {site!r}: refused; only the tool's own page may send requests")
    if method == "POST" and headers.get(TOKEN_HEADER) != token:
        raise Refused(403, f"{TOKEN_HEADER}: missing or wrong; reload the page (the token changes "
                           "when the tool restarts)")


def content_length(value: str | None, limit: int) -> int:
    """The announced body length, refused on the header alone.

    Parameters
    ----------
    value : str or None
        The Content-Length header.
    limit : int
        The largest body accepted, bytes.

    Returns
    -------
    int, 0 to ``limit``

    Raises
    ------
    Refused
        400 for a malformed length, 413 past the limit (the body is never read).
    """
    text = (value or "0").strip()
    if not text.isdigit() or len(text) > 15:
        if text.isdigit():
            raise Refused(413, f"a body of {text} bytes is over the limit of {limit} bytes")
        raise Refused(400, f"Content-Length {text[:40]!r}: expected a number of bytes")
    n = int(text)
    if n > limit:
        raise Refused(413, f"a body of {n} bytes is over the limit of {limit} bytes ({limit // (1024 * 1024)} MB)")
    return n


def prune_jobs(jobs: dict) -> None:
    """Drop the oldest finished jobs past :data:`MAX_FINISHED_JOBS`; refuse
    a new job while :data:`MAX_RUNNING_JOBS` run (Refused 429)."""
    done = sorted((j for j in jobs.values() if j.state != "running"), key=lambda j: j.finished or time.time())
    for j in done[:max(0, len(done) - MAX_FINISHED_JOBS)]:
        jobs.pop(j.id, None)
    running = sum(1 for j in jobs.values() if j.state == "running")
    if running >= MAX_RUNNING_JOBS:
        raise Refused(429, f"{running} jobs are running (the limit is {MAX_RUNNING_JOBS}); "
                           "wait for one to finish")
