"""``autorig view OUT --edit``, the server side: re-rig with edited joints, and every refusal.

The folder is rigged with the tests' tiny weights; the server runs in this process
(:func:`autorig.viewer.server.serve_in_thread`), and requests are made with http.client so
that each header (Host, Origin, token, type, length) can be set or left out. The page itself
is driven in Chromium by tests/test_viewer.py.
"""
from __future__ import annotations

import hashlib
import http.client
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from autorig.skeleton import JOINT_INDEX, JOINT_NAMES

from _rig_helpers import REPO, humanoid, tiny_weights, write_obj


def _cli(*args):
    env = dict(os.environ, PYTHONPATH=str(REPO) + os.pathsep + os.environ.get("PYTHONPATH", ""))
    return subprocess.run([sys.executable, "-m", "autorig", *map(str, args)], capture_output=True, text=True,
                          env=env, timeout=600)


def _tree(d: Path) -> dict[str, str]:
    """Every file under ``d`` (hidden ones included) -> its hash."""
    return {str(p.relative_to(d)): hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(d.rglob("*"))
            if p.is_file()}


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    d = tmp_path_factory.mktemp("edit")
    c = humanoid("walk", n=3000, yaw=10.0)
    src = write_obj(d / "walker.obj", c.verts, c.faces)
    out = d / "out"
    p = _cli("rig", src, "-o", out, "--weights", tiny_weights(), "--up-axis", "Y", "--no-preview")
    assert p.returncode == 0, p.stderr
    (out / "notes.txt").write_text("a file of the user's: a re-rig keeps it")
    return out


@pytest.fixture(scope="module")
def server(folder):
    from autorig.viewer.server import serve_in_thread

    srv, url = serve_in_thread(folder, edit=True)
    assert url.endswith("/?token=" + srv.token) and len(srv.token) >= 24
    yield srv
    srv.shutdown()
    srv.server_close()


def _request(srv, method, path, body=None, headers=None, host=None):
    port = srv.server_address[1]
    conn = http.client.HTTPConnection("127.0.0.1", port, timeout=120)
    h = {"Host": f"127.0.0.1:{port}" if host is None else host}
    h.update(headers or {})
    conn.putrequest(method, path, skip_host=True, skip_accept_encoding=True)
    for k, v in h.items():
        if v is not None:
            conn.putheader(k, v)
    conn.endheaders(body)
    r = conn.getresponse()
    data = r.read()
    conn.close()
    return r.status, (json.loads(data) if data and r.getheader("Content-Type", "").startswith("application/json")
                      else data)


def _joints(folder: Path) -> dict[str, list[float]]:
    rep = json.loads((folder / "report.json").read_text())
    return {n: v["posed"] for n, v in rep["joints"].items()}


def _post(srv, path, obj=None, raw=None, **headers):
    port = srv.server_address[1]
    body = raw if raw is not None else json.dumps(obj).encode()
    h = {"Content-Type": "application/json", "Content-Length": str(len(body)), "X-Autorig-Token": srv.token,
         "Origin": f"http://127.0.0.1:{port}"}
    h.update(headers)
    return _request(srv, "POST", path, body, h)


@pytest.mark.parametrize("case", ["no_token", "wrong_token", "foreign_origin", "null_origin", "foreign_host",
                                  "rebinding_host", "text_type", "form_type", "too_large", "no_length", "not_json",
                                  "nan", "unknown", "far", "markers", "bad_shape", "no_action"])
def test_refused_writes_change_nothing(server, folder, case):
    parent = folder.parent
    before, around = _tree(folder), sorted(p.name for p in parent.iterdir())
    j = {"joints": _joints(folder)}
    port = server.server_address[1]
    status = None
    if case == "no_token":
        status, ans = _post(server, "/api/rig", j, **{"X-Autorig-Token": None})
    elif case == "wrong_token":
        # the last character changed: a token that ends in "x" already must not be sent as itself (1 in 64)
        wrong = server.token[:-1] + ("y" if server.token.endswith("x") else "x")
        assert wrong != server.token
        status, ans = _post(server, "/api/rig", j, **{"X-Autorig-Token": wrong})
    elif case == "foreign_origin":
        status, ans = _post(server, "/api/rig", j, Origin="http://evil.example")
    elif case == "null_origin":
        status, ans = _post(server, "/api/rig", j, Origin="null")
    elif case in ("foreign_host", "rebinding_host"):
        host = "evil.example" if case == "foreign_host" else f"rebind.evil.example:{port}"
        body = json.dumps(j).encode()
        status, ans = _request(server, "POST", "/api/rig", body, {"Content-Type": "application/json",
                                                                   "Content-Length": str(len(body)),
                                                                   "X-Autorig-Token": server.token}, host=host)
    elif case == "text_type":
        status, ans = _post(server, "/api/rig", j, **{"Content-Type": "text/plain"})
    elif case == "form_type":
        status, ans = _post(server, "/api/joints", j, **{"Content-Type": "application/x-www-form-urlencoded"})
    elif case == "too_large":
        status, ans = _post(server, "/api/rig", raw=b" " * (70 << 10) + json.dumps(j).encode())
    elif case == "no_length":
        status, ans = _post(server, "/api/rig", raw=b"", **{"Content-Length": None})
    elif case == "not_json":
        status, ans = _post(server, "/api/rig", raw=b"{joints: nope")
    elif case == "nan":
        j["joints"]["LeftHand"] = [float("nan"), 0.0, 0.0]
        status, ans = _post(server, "/api/rig", raw=json.dumps(j).encode())
    elif case == "unknown":
        j["joints"]["LeftKnee"] = [0.0, 0.5, 0.0]
        status, ans = _post(server, "/api/rig", j)
    elif case == "far":
        j["joints"]["LeftHand"] = [0.0, 50.0, 0.0]
        status, ans = _post(server, "/api/rig", j)
    elif case == "markers":
        j["joints"] = {"left_knee": j["joints"]["LeftLeg"]}
        status, ans = _post(server, "/api/rig", j)
    elif case == "bad_shape":
        status, ans = _post(server, "/api/joints", {"joints": [1, 2, 3]})
    elif case == "no_action":
        status, ans = _post(server, "/api/../../etc/passwd", j)
    expected = {"no_token": 403, "wrong_token": 403, "foreign_origin": 403, "null_origin": 403, "foreign_host": 403,
                "rebinding_host": 403, "text_type": 415, "form_type": 415, "too_large": 413, "no_length": 411,
                "not_json": 400, "nan": 400, "unknown": 400, "far": 400, "markers": 400, "bad_shape": 400,
                "no_action": 404}[case]
    assert status == expected, (status, ans)
    assert isinstance(ans, dict) and ans.get("error") and "\n" not in ans["error"]
    assert _tree(folder) == before and sorted(p.name for p in parent.iterdir()) == around


def test_reads_need_the_servers_own_host(server, folder):
    port = server.server_address[1]
    st, body = _request(server, "GET", "/files/report.json")
    assert st == 200 and body["joints"]
    assert _request(server, "GET", "/files/report.json", host=f"localhost:{port}")[0] == 200
    for host in ("evil.example", f"evil.example:{port}", f"127.0.0.1:{port + 1}", ""):
        assert _request(server, "GET", "/files/report.json", host=host)[0] == 403, host
    st, body = _request(server, "GET", "/manifest.json")
    assert body["edit"] is True


def test_rerig_moves_a_joint_and_keeps_the_rest_of_the_folder(server, folder):
    parent = folder.parent
    around = sorted(p.name for p in parent.iterdir())
    auto = _joints(folder)
    j = {n: list(v) for n, v in auto.items()}
    H = float(np.ptp([v[1] for v in auto.values()]))
    j["LeftHand"] = [auto["LeftHand"][0], auto["LeftHand"][1] + 0.04 * H, auto["LeftHand"][2]]
    glb_before = (folder / "rigged.glb").read_bytes()
    st, ans = _post(server, "/api/rig", {"joints": j})
    assert st == 200 and ans["ok"] and ans["given"] == list(JOINT_NAMES), ans
    rep = json.loads((folder / "report.json").read_text())
    for n in JOINT_NAMES:  # every posted joint is the new rig's, exactly
        np.testing.assert_allclose(rep["joints"][n]["posed"], j[n], atol=1e-6)
    assert rep["given_joints"]["source"] == "viewer"
    assert rep["automatic_joints"] == auto  # the reset goes back to the automatic rig
    assert (folder / "rigged.glb").read_bytes() != glb_before
    z = np.load(folder / "weights.npz")
    np.testing.assert_allclose(z["posed_joints"][JOINT_INDEX["LeftHand"]], j["LeftHand"], atol=1e-6)
    assert (folder / "notes.txt").read_text().startswith("a file of the user's")
    assert not [p for p in folder.iterdir() if p.name.startswith((".autorig-update", ".autorig-old"))]  # no leftovers
    assert sorted(p.name for p in parent.iterdir()) == around  # nothing written beside the folder

    # a second re-rig from that one still knows the automatic rig
    st, ans = _post(server, "/api/rig", {"joints": auto})
    assert st == 200
    rep = json.loads((folder / "report.json").read_text())
    assert rep["automatic_joints"] == auto


def test_save_joints_writes_a_joints_file_for_the_cli(server, folder):
    st, ans = _post(server, "/api/joints", {"joints": _joints(folder)})
    assert st == 200 and ans["path"] == "joints.json"
    from autorig.io.joints_file import read_joints_file

    g = read_joints_file(folder / "joints.json")
    assert g.names == list(JOINT_NAMES)
    R = np.asarray(json.loads((folder / "report.json").read_text())["up_axis_rotation"])
    np.testing.assert_allclose(g.array() @ R.T, np.array(list(_joints(folder).values())), atol=1e-5)


def test_a_failed_rerig_leaves_the_old_rig(server, folder, tmp_path):
    before = _tree(folder)
    rep = json.loads((folder / "report.json").read_text())
    src = Path(rep["input_path"])
    moved = tmp_path / "elsewhere.obj"
    src.rename(moved)  # the input is gone: the re-rig fails
    try:
        st, ans = _post(server, "/api/rig", {"joints": _joints(folder)})
    finally:
        moved.rename(src)
    assert st == 400 and "is not there any more" in ans["error"]
    assert _tree(folder) == before


def test_writes_are_refused_without_edit_mode(folder):
    from autorig.viewer.server import serve_in_thread

    srv, url = serve_in_thread(folder)
    try:
        assert "token" not in url
        before = _tree(folder)
        st, ans = _post(srv, "/api/rig", {"joints": _joints(folder)})
        assert st == 405 and _tree(folder) == before
    finally:
        srv.shutdown()
        srv.server_close()


def test_view_edit_needs_a_rig_folder(tmp_path):
    (tmp_path / "x.glb").write_bytes(b"glTF")
    p = _cli("view", tmp_path, "--edit", "--no-browser")
    assert p.returncode == 1 and len(p.stderr.strip().splitlines()) == 1 and "report.json" in p.stderr
