"""Issue 15 over HTTP against a running app: one test per class (foreign
Host, cross-site writes, reads outside the working folder, malformed
requests, bodies refused on the header, costly small requests, load)."""

import http.client
import json
import socket
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from catamap.app import guard
from catamap.app.server import App, start_in_thread
from catamap.model import calibration as calib_mod


@pytest.fixture(scope="module")
def work(tmp_path_factory):
    d = tmp_path_factory.mktemp("work")
    (d / "robot.yaml").write_text(calib_mod.reference().to_yaml())
    outside = tmp_path_factory.mktemp("outside")
    (outside / "secret.yaml").write_text("TOPSECRET-field-value\n")
    return d, outside


@pytest.fixture(scope="module")
def app(work):
    srv = start_in_thread(App(calib_mod.reference(), np.full((480, 640, 3), 90, np.uint8), "grey", workdir=work[0]))
    yield srv
    srv.shutdown()
    srv.server_close()


def call(srv, method, path, body=None, headers=None, token=True):
    host, port = srv.server_address[:2]
    conn = http.client.HTTPConnection(host, port, timeout=30)
    h = {"Content-Type": "application/json"} if isinstance(body, dict) else {}
    if token and method == "POST":
        h[guard.TOKEN_HEADER] = srv.app.token
    h.update(headers or {})
    data = json.dumps(body).encode() if isinstance(body, dict) else body
    conn.request(method, path, body=data, headers=h)
    res = conn.getresponse()
    out = res.read()
    conn.close()
    try:
        return res.status, json.loads(out)
    except ValueError:
        return res.status, out


def doc():
    return calib_mod.reference().to_dict()


def test_foreign_host_is_refused(app, work):
    before = (work[0] / "robot.yaml").read_text()
    assert call(app, "GET", "/api/state", headers={"Host": "evil.example.com"})[0] == 403
    st, _ = call(app, "POST", "/api/save", {"name": "robot.yaml", "calib": doc()}, {"Host": "evil.example.com:80"})
    assert st == 403 and (work[0] / "robot.yaml").read_text() == before
    assert call(app, "GET", "/api/state")[0] == 200


@pytest.mark.parametrize("headers,token", [
    ({"Content-Type": "text/plain"}, True),                      # a cross-site "simple" request
    ({"Origin": "http://evil.example.com"}, True),
    ({"Sec-Fetch-Site": "cross-site"}, True),
    ({}, False),                                                 # no session token
])
def test_cross_site_writes_are_refused(app, work, headers, token):
    before = sorted(p.name for p in work[0].iterdir())
    for path, body in (("/api/save", {"name": "robot.yaml", "calib": doc()}),
                       ("/api/export", {"calib": doc(), "format": "npz", "save_as": "m.npz"})):
        st, res = call(app, "POST", path, body, headers, token=token)
        assert st in (403, 415) and "error" in res
    assert sorted(p.name for p in work[0].iterdir()) == before


def test_fields_outside_the_folder_are_refused_alike(app, work):
    msgs = set()
    for name in (str(work[1] / "secret.yaml"), "../outside/secret.yaml", str(work[1] / "missing.yaml"), "/etc/passwd"):
        st, res = call(app, "POST", "/api/update", {"calib": doc(), "image": "", "options": {"field": name}})
        assert st == 403 and "TOPSECRET" not in res["error"]
        msgs.add(res["error"].split(":", 1)[1])
    assert len(msgs) <= 2  # the message names the path given, never whether it exists


@pytest.mark.parametrize("body", [
    b"[" * 100000,
    {"calib": doc(), "image": "", "options": {"grid_step_mm": 0}},
    {"calib": doc(), "image": "", "options": {"grid_circles_mm": [1000.0] * 20000}},
    {"calib": doc(), "image": "", "options": {"grid_spacing_mm": 1}},
    {"calib": doc(), "image": "", "options": {"mm_per_px": 1, "extent_mm": 8192}},
    {"calib": dict(doc(), camera=dict(doc()["camera"], image_size_px=[100000, 100000]))},
])
def test_malformed_or_costly_requests_get_400(app, body):
    headers = {"Content-Type": "application/json"} if isinstance(body, bytes) else None
    paths = ("/api/update",) if isinstance(body, bytes) or "options" in body else ("/api/update", "/api/params",
                                                                                   "/api/map", "/api/export")
    for path in paths:
        st, res = call(app, "POST", path, body, headers)
        assert st == 400 and "error" in res


def test_yaml_bomb_to_parse_is_refused(app):
    bomb = "a: &a [x, x, x, x, x, x, x, x, x]\n" + "".join(
        f"{c}: &{c} [{', '.join(['*' + p] * 9)}]\n" for p, c in zip("abcdefgh", "bcdefghi"))
    st, res = call(app, "POST", "/api/parse", {"text": bomb, "name": "b.yaml"})
    assert st == 400 and "aliases" in res["error"]


def _raw(app, head: bytes, timeout=5.0) -> bytes:
    s = socket.create_connection(app.server_address[:2], timeout=timeout)
    s.sendall(head)
    out = s.recv(65536)
    s.close()
    return out


@pytest.mark.parametrize("length", ["209715200", "99999999999999999999", "12abc"])
def test_bodies_are_refused_on_the_header(app, length):
    host, port = app.server_address[:2]
    head = (f"POST /api/update HTTP/1.1\r\nHost: {host}:{port}\r\nContent-Type: application/json\r\n"
            f"{guard.TOKEN_HEADER}: {app.app.token}\r\nContent-Length: {length}\r\n\r\n").encode()
    answer = _raw(app, head + b"{" * 1000)
    assert answer.startswith((b"HTTP/1.1 413", b"HTTP/1.1 400"))


def test_jobs_are_capped_and_pruned(app, monkeypatch):
    class Job:
        def __init__(self, i, state):
            self.id, self.state, self.finished = str(i), state, float(i)
    jobs = {str(i): Job(i, "done") for i in range(40)}
    guard.prune_jobs(jobs)
    assert len(jobs) == guard.MAX_FINISHED_JOBS
    jobs.update({f"r{i}": Job(100 + i, "running") for i in range(guard.MAX_RUNNING_JOBS)})
    with pytest.raises(guard.Refused) as exc:
        guard.prune_jobs(jobs)
    assert exc.value.status == 429


def test_fifty_parallel_requests_are_all_answered(app):
    points = {"calib": doc(), "points": [[320.0, 100.0]]}
    with ThreadPoolExecutor(50) as pool:
        results = list(pool.map(lambda _: call(app, "POST", "/api/trace", points)[0], range(50)))
    assert results == [200] * 50


def test_a_client_that_leaves_early_leaves_no_traceback(app, capfd):
    host, port = app.server_address[:2]
    for _ in range(5):
        s = socket.create_connection((host, port))
        s.sendall(f"GET /api/state HTTP/1.1\r\nHost: {host}:{port}\r\n\r\n".encode())
        s.close()
    done = threading.Event()
    threading.Timer(1.0, done.set).start()
    done.wait()
    assert "Traceback" not in capfd.readouterr().err
