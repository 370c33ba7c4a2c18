"""A TLS + ACL router over real Zenoh on 127.0.0.1: who gets in, and who may do what.

One router (a Zenoh session in router mode) listens on ``tls/`` with mutual TLS
and the ACL of a small deployment made by ``aatc.security.bundle``.  Every
denial test runs a positive control in the same test (the same kind of message,
sent by the identity allowed to, does arrive), so none passes vacuously; the
denied message is sent first and the window after the control has arrived is
bounded.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import zenoh

from aatc.config import free_port, zenoh_config
from aatc.security.bundle import load_acl, write_bundle
from aatc.security.identities import Deployment
from aatc.security.zconfig import BundlePaths, client_config, router_config
from aatc.wire import keys

pytest.importorskip("cryptography", reason="aatc certs needs the cryptography package")

#: How long a denied message is given to show up after its control arrived.
QUIET_S = 0.4
ARRIVE_S = 5.0


def _deployment() -> Deployment:
    return Deployment.build(
        {"router-1": []},
        frontends=["fe-1"],
        backends=["a1-a"],
        planners=["planner-1"],
        operators=["operator"],
        drones=["d1", "d2"],
    )


class Net:
    """The router and one client session per identity, opened on demand."""

    def __init__(self, root: Path) -> None:
        self.deployment = _deployment()
        # d3 is issued, then revoked: its certificate is valid, the ACL no longer names it.
        revoked = Deployment.build({}, operators=[], drones=["d3"])
        write_bundle(root / "certs", self.deployment.merged(revoked))
        write_bundle(root / "certs", self.deployment, revoke=["d3"])
        self.paths = BundlePaths((root / "certs").resolve())
        self.by_name = {i.name: i for i in self.deployment.identities}
        self.by_name["d3"] = revoked.identities[0]
        self.addr = f"127.0.0.1:{free_port()}"
        extra = router_config(self.paths, self.by_name["router-1"], load_acl(self.paths))
        self.router = zenoh.open(zenoh_config("router", listen=[f"tls/{self.addr}"], extra=extra))
        self.sessions: dict[str, zenoh.Session] = {}

    def __getitem__(self, name: str) -> zenoh.Session:
        """The session of identity ``name`` ("router-1": an observer allowed everything)."""
        if name not in self.sessions:
            extra = client_config(self.paths, self.by_name[name])
            self.sessions[name] = zenoh.open(
                zenoh_config("client", connect=[f"tls/{self.addr}"], extra=extra)
            )
        return self.sessions[name]

    def close(self) -> None:
        for s in self.sessions.values():
            s.close()
        self.router.close()


@pytest.fixture(scope="module")
def net(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Net]:
    n = Net(tmp_path_factory.mktemp("security"))
    yield n
    n.close()


class Inbox:
    """Payloads received by a callback; wait for one, or for a bounded quiet window."""

    def __init__(self) -> None:
        self.items: list[bytes] = []
        self._cv = threading.Condition()

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cv:
            self.items.append(sample.payload.to_bytes())
            self._cv.notify_all()

    def wait_for(self, payload: bytes, timeout_s: float = ARRIVE_S) -> bool:
        with self._cv:
            return self._cv.wait_for(lambda: payload in self.items, timeout_s)


def _settle() -> None:
    # Declarations travel to the router before data does; give them a moment.
    time.sleep(0.3)


def _answers(session: zenoh.Session, key: str, payload: bytes = b"") -> list[bytes]:
    return [r.ok.payload.to_bytes() for r in session.get(key, payload=payload, timeout=1.5) if r.ok]


def _denied_put(
    net: Net,
    observer: str,
    key_sub: str,
    attack: Callable[[], None],
    control: Callable[[], None],
    control_payload: bytes,
    attack_payload: bytes,
) -> None:
    """``observer`` subscribed to ``key_sub`` sees the control's put, never the attack's."""
    inbox = Inbox()
    sub = net[observer].declare_subscriber(key_sub, inbox)
    try:
        _settle()
        attack()
        time.sleep(0.1)
        control()
        assert inbox.wait_for(control_payload), "positive control never arrived"
        time.sleep(QUIET_S)
        assert attack_payload not in inbox.items
    finally:
        sub.undeclare()


# --- authentication -------------------------------------------------------------------


def _try_open(net: Net, endpoint: str, extra: dict) -> bool:
    try:
        zenoh.open(zenoh_config("client", connect=[endpoint], extra=extra)).close()
    except Exception:  # zenoh's ZError: refused
        return False
    return True


def test_an_unauthenticated_client_cannot_connect(net: Net, tmp_path: Path) -> None:
    ca_only = {"transport": {"link": {"tls": {"root_ca_certificate": str(net.paths.ca_cert)}}}}
    # Another CA issues the very same names: its certificates are still refused.
    write_bundle(tmp_path / "other", _deployment())
    foreign = client_config(BundlePaths((tmp_path / "other").resolve()), net.by_name["d1"])
    foreign["transport"]["link"]["tls"]["root_ca_certificate"] = str(net.paths.ca_cert)
    assert not _try_open(net, f"tcp/{net.addr}", {}), "plain TCP to the TLS port got in"
    assert not _try_open(net, f"tls/{net.addr}", ca_only), "TLS without a client certificate"
    assert not _try_open(net, f"tls/{net.addr}", foreign), "a certificate of another CA"
    # Positive control: the drone's own credential connects.
    assert _try_open(net, f"tls/{net.addr}", client_config(net.paths, net.by_name["d1"]))


def test_an_embedded_config_works_anywhere(net: Net, tmp_path: Path) -> None:
    import shutil
    import stat

    from aatc.security.zconfig import embedded

    doc = embedded(client_config(net.paths, net.by_name["d1"]), lambda p: Path(p).read_bytes())
    tls = doc["transport"]["link"]["tls"]
    assert "connect_private_key" not in tls and tls["connect_private_key_base64"]
    assert _try_open(net, f"tls/{net.addr}", doc)
    # ``aatc certs --embed`` writes such files, private to their owner.
    out = tmp_path / "embedded"
    shutil.copytree(Path(net.paths.root), out)
    write_bundle(out, Deployment(), embed=True)
    cfg = out / "zenoh" / "drone" / "d1.json5"
    assert stat.S_IMODE(cfg.stat().st_mode) == 0o600
    moved = tmp_path / "elsewhere.json5"
    shutil.copy(cfg, moved)
    shutil.rmtree(out)  # nothing of the folder is needed any more
    from aatc.config import load_config_file

    assert _try_open(net, f"tls/{net.addr}", load_config_file(moved))


def test_a_revoked_drone_gets_in_but_may_do_nothing(net: Net) -> None:
    key = keys.drone_telemetry("d3", "gcpvj0")
    _denied_put(
        net, "fe-1", keys.DRONE_TELEMETRY_ALL,
        attack=lambda: net["d3"].put(key, b"revoked d3"),
        control=lambda: net["d1"].put(keys.drone_telemetry("d1", "gcpvj0"), b"d1 still flies"),
        control_payload=b"d1 still flies", attack_payload=b"revoked d3",
    )  # fmt: skip
    asked, qbl = _served(net, "fe-1", keys.DRONE_REGISTER_ALL)
    try:
        _settle()
        assert _answers(net["d3"], keys.drone_register("d3"), b"d3") == []
        assert _answers(net["d1"], keys.drone_register("d1"), b"d1") == [b"answer"]
        assert asked == ["d1"]
    finally:
        qbl.undeclare()  # type: ignore[attr-defined]


# --- what a drone may not do ------------------------------------------------------------


def test_a_drone_cannot_publish_another_drones_telemetry(net: Net) -> None:
    # d1's rule covers its own reports from any cell (its key carries its position's).
    key, elsewhere = keys.drone_telemetry("d1", "gcpvj0"), keys.drone_telemetry("d1", "u10hb7")
    _denied_put(
        net, "fe-1", keys.DRONE_TELEMETRY_ALL,
        attack=lambda: net["d2"].put(key, b"forged by d2"),
        control=lambda: net["d1"].put(elsewhere, b"d1 itself"),
        control_payload=b"d1 itself", attack_payload=b"forged by d2",
    )  # fmt: skip


def test_a_drone_cannot_read_another_drones_commands(net: Net) -> None:
    own, spy, spy_all = Inbox(), Inbox(), Inbox()
    subs = [
        net["d1"].declare_subscriber(keys.drone_command("d1"), own),
        net["d2"].declare_subscriber(keys.drone_command("d1"), spy),
        net["d2"].declare_subscriber(keys.DRONE_COMMAND_ALL, spy_all),
    ]
    try:
        _settle()
        net["fe-1"].put(keys.drone_command("d1"), b"command for d1")
        assert own.wait_for(b"command for d1"), "the drone's own command never arrived"
        time.sleep(QUIET_S)
        assert spy.items == [] and spy_all.items == []
    finally:
        for s in subs:
            s.undeclare()


def test_a_drone_cannot_publish_commands(net: Net) -> None:
    key = keys.drone_command("d1")
    # (The operator observes: a session hears its own puts locally, without a router.)
    _denied_put(
        net, "operator", keys.DRONE_COMMAND_ALL,
        attack=lambda: (net["d2"].put(key, b"evil"), net["d1"].put(key, b"evil")),
        control=lambda: net["fe-1"].put(key, b"from the frontend"),
        control_payload=b"from the frontend", attack_payload=b"evil",
    )  # fmt: skip


def test_a_drone_cannot_put_on_internal_keys(net: Net) -> None:
    for key in (keys.area_key("a1", "halo"), keys.area_key("a1", "cmd"), keys.FE_SESSION,
                keys.CLOCK_TICK, keys.ENV, keys.ASSIGN_TABLE):  # fmt: skip
        _denied_put(
            net, "router-1", key,
            attack=lambda k=key: net["d1"].put(k, b"evil"),
            control=lambda k=key: net["router-1"].put(k, b"ok"),
            control_payload=b"ok", attack_payload=b"evil",
        )  # fmt: skip
    # And the ones allowed to publish an area's halo rows (the neighbours' actives) do reach
    # the pair's member; a frontend no longer relays rows in real time.
    _denied_put(
        net, "a1-a", keys.area_key("a1", "halo"),
        attack=lambda: net["fe-1"].put(keys.area_key("a1", "halo"), b"evil"),
        control=lambda: net["a1-a"].put(keys.area_key("a1", "halo"), b"rows"),
        control_payload=b"rows", attack_payload=b"evil",
    )  # fmt: skip
    # A member takes its cells' telemetry from the routers: a drone's report reaches it.
    cell = keys.drone_telemetry("d1", "gcpvj0")
    _denied_put(
        net, "a1-a", keys.telemetry_in_cell("gcpvj"),
        attack=lambda: net["d2"].put(cell, b"forged by d2"),
        control=lambda: net["d1"].put(cell, b"d1 itself"),
        control_payload=b"d1 itself", attack_payload=b"forged by d2",
    )  # fmt: skip


def _served(net: Net, server: str, key: str) -> tuple[list[str], object]:
    """A queryable of ``server`` on ``key`` that answers and counts its callers."""
    asked: list[str] = []

    def on_query(q: zenoh.Query) -> None:
        asked.append(q.payload.to_bytes().decode() if q.payload else "")
        q.reply(q.key_expr, b"answer")

    return asked, net[server].declare_queryable(key, on_query, complete=True)


@pytest.mark.parametrize(
    ("server", "key", "allowed"),
    [
        ("fe-1", keys.ENV, "operator"),
        ("fe-1", keys.LOCKSTEP_TICK, "operator"),
        ("fe-1", keys.STATUS, "operator"),
        ("fe-1", keys.AIRSPACE, "operator"),
        ("a1-a", keys.area_key("a1", "airspace"), "fe-1"),
        ("a1-a", keys.area_key("a1", "env"), "fe-1"),
        ("a1-a", keys.area_key("a1", "register"), "fe-1"),
        ("a1-a", keys.area_key("a1", "snapshot"), "a1-a"),
        ("planner-1", keys.PLANNER_ROUTE, "operator"),
        ("planner-1", keys.PLANNER_AIRSPACE, "fe-1"),
        ("fe-1", keys.drone_register("d1"), "d1"),
    ],
)
def test_a_drone_cannot_query_what_is_not_its_own(
    net: Net, server: str, key: str, allowed: str
) -> None:
    asked, qbl = _served(net, server, key)
    try:
        _settle()
        # d2 may query its own registration only: d1's, the environment, areas, routes: no.
        assert _answers(net["d2"], key, b"d2") == []
        assert _answers(net[allowed], key, allowed.encode()) == [b"answer"], "positive control"
        assert asked == [allowed]
    finally:
        qbl.undeclare()  # type: ignore[attr-defined]


def test_a_drone_cannot_read_the_assignment_table(net: Net) -> None:
    # The routers serve the table from their own session (``AssignmentServer``).
    qbl = net.router.declare_queryable(
        keys.ASSIGN_TABLE, lambda q: q.reply(q.key_expr, b"the table"), complete=True
    )
    try:
        _settle()
        assert _answers(net["d1"], keys.ASSIGN_TABLE) == []
        assert _answers(net["fe-1"], keys.ASSIGN_TABLE) == [b"the table"], "positive control"
    finally:
        qbl.undeclare()


def test_a_drone_cannot_serve_what_services_serve(net: Net) -> None:
    # A drone posing as the registration service (or the environment) gets no query.
    asked, qbl = _served(net, "d2", keys.DRONE_REGISTER_ALL)
    env_asked, env_qbl = _served(net, "d2", keys.ENV)
    real, real_qbl = _served(net, "fe-1", keys.DRONE_REGISTER_ALL)
    try:
        _settle()
        assert _answers(net["d1"], keys.drone_register("d1"), b"d1") == [b"answer"]
        assert _answers(net["operator"], keys.ENV, b"operator") == []
        assert real == ["d1"], "positive control: the frontend served the drone"
        assert asked == [] and env_asked == []
    finally:
        for q in (qbl, env_qbl, real_qbl):
            q.undeclare()  # type: ignore[attr-defined]


class KeyInbox(Inbox):
    """Key expressions of the samples received (a liveliness sample has no payload)."""

    def __call__(self, sample: zenoh.Sample) -> None:
        with self._cv:
            self.items.append(str(sample.key_expr).encode())
            self._cv.notify_all()


def _tokens_seen(session: zenoh.Session) -> list[str]:
    """The liveliness tokens on aatc/alive/fe/* that a get from ``session`` returns."""
    replies = session.liveliness().get(keys.ALIVE_FE_ALL, timeout=1.0)
    return [str(r.ok.key_expr) for r in replies if r.ok]


def test_a_drone_cannot_touch_liveliness(net: Net) -> None:
    want, fake = keys.alive_fe("fe-1"), keys.alive_fe("fake-fe")
    watched, by_d2 = KeyInbox(), KeyInbox()
    subs = [
        net["operator"].liveliness().declare_subscriber(keys.ALIVE_FE_ALL, watched),
        net["d2"].liveliness().declare_subscriber(keys.ALIVE_FE_ALL, by_d2),
    ]
    tokens = [net["d1"].liveliness().declare_token(fake)]
    try:
        _settle()
        tokens.append(net["fe-1"].liveliness().declare_token(want))
        assert watched.wait_for(want.encode()), "positive control: the operator is told"
        time.sleep(QUIET_S)
        assert fake.encode() not in watched.items, "a drone declared a frontend's token"
        # Nor may a drone watch who is alive...
        assert by_d2.items == []
        # ...or ask.  A get is the operator's tools' way (aatc cluster status): each asks
        # from a session of its own.  (A get from a session that also holds a liveliness
        # subscriber came back empty now and then under load, the router holding the
        # token all along: see drill.py's watcher.)
        asker = zenoh.open(
            zenoh_config(
                "client",
                connect=[f"tls/{net.addr}"],
                extra=client_config(net.paths, net.by_name["operator"]),
            )
        )
        try:
            deadline = time.monotonic() + ARRIVE_S
            live = _tokens_seen(asker)
            while want not in live and time.monotonic() < deadline:
                time.sleep(0.1)
                live = _tokens_seen(asker)
        finally:
            asker.close()
        assert want in live, "positive control: the operator's get finds the frontend"
        assert fake not in live
        assert _tokens_seen(net["d2"]) == []
    finally:
        for t in tokens:
            t.undeclare()
        for sub in subs:
            sub.undeclare()


# --- services work in their roles -------------------------------------------------------


def test_services_work_in_their_roles(net: Net) -> None:
    # backend -> frontends: the tick's command batch; frontend -> drone: its command.
    batch, cmd = Inbox(), Inbox()
    subs = [
        net["fe-1"].declare_subscriber(keys.AREA_CMD_ALL, batch),
        net["d1"].declare_subscriber(keys.drone_command("d1"), cmd),
    ]
    pub = net["a1-a"].declare_publisher(keys.area_key("a1", "cmd"))
    try:
        _settle()
        pub.put(b"batch")
        assert batch.wait_for(b"batch")
        net["fe-1"].put(keys.drone_command("d1"), b"go")
        assert cmd.wait_for(b"go")
        # The operator loads the environment through the frontend; the planner answers routes.
        _, q1 = _served(net, "fe-1", keys.ENV)
        _, q2 = _served(net, "planner-1", keys.PLANNER_ROUTE)
        _settle()
        assert _answers(net["operator"], keys.ENV, b"op") == [b"answer"]
        assert _answers(net["operator"], keys.PLANNER_ROUTE, b"op") == [b"answer"]
        # ...but an operator may not publish a drone's command.
        net["operator"].put(keys.drone_command("d1"), b"operator command")
        net["fe-1"].put(keys.drone_command("d1"), b"after")
        assert cmd.wait_for(b"after")
        time.sleep(QUIET_S)
        assert b"operator command" not in cmd.items
        q1.undeclare()  # type: ignore[attr-defined]
        q2.undeclare()  # type: ignore[attr-defined]
    finally:
        pub.undeclare()
        for s in subs:
            s.undeclare()


# --- aatc certs ---------------------------------------------------------------------------


def test_aatc_certs_is_idempotent_and_keeps_keys_private(tmp_path: Path) -> None:
    import json
    import stat
    import subprocess
    import sys

    from cryptography import x509

    root = Path(__file__).resolve().parents[2]
    out = tmp_path / "certs"

    def certs(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run(
            [sys.executable, "-m", "aatc.cli", "certs", "--out", str(out), *args],
            cwd=root, capture_output=True, text=True, timeout=120,
        )  # fmt: skip

    first = certs("--compose", "--drone", "d1")
    assert first.returncode == 0, first.stderr
    ca = (out / "ca.pem").read_bytes()
    fe_cert = (out / "certs" / "fe-1.pem").read_bytes()
    for key in [out / "ca.key", *out.glob("keys/**/*.key")]:
        assert stat.S_IMODE(key.stat().st_mode) == 0o600, key
    router = x509.load_pem_x509_certificate((out / "certs" / "router-1.pem").read_bytes())
    san = router.extensions.get_extension_for_class(x509.SubjectAlternativeName).value
    assert {"router-1", "localhost"} <= set(san.get_values_for_type(x509.DNSName))
    assert "127.0.0.1" in {str(ip) for ip in san.get_values_for_type(x509.IPAddress)}
    names = {i["name"] for i in json.loads((out / "identities.json").read_text())["identities"]}
    assert {"router-1", "router-2", "fe-1", "fe-2", "a1-a", "a1-b", "a2-a", "a2-b",
            "planner-1", "planner-2", "operator", "d1"} <= names  # fmt: skip
    # Re-run with one more drone: the CA and the existing certificates are kept.
    second = certs("--compose", "--drone", "d1", "--drone", "d9")
    assert second.returncode == 0, second.stderr
    assert "issued 1, kept" in second.stdout
    assert (out / "ca.pem").read_bytes() == ca
    assert (out / "certs" / "fe-1.pem").read_bytes() == fe_cert
    acl = (out / "acl.json5").read_text()
    assert "aatc-drone.d9" in acl and "aatc-drone.d1" in acl
    cfg = json.loads((out / "zenoh" / "operator.json5").read_text())
    assert cfg["connect"]["endpoints"] == ["tls/router-1:7447", "tls/router-2:7447"]
    # Revoked: out of the ACL, and not issued again by a later run that lists it.
    revoked = certs("--revoke", "d9")
    assert revoked.returncode == 0 and "revoked aatc-drone.d9" in revoked.stdout
    again = certs("--compose", "--drone", "d9")
    assert again.returncode == 0, again.stderr
    assert "aatc-drone.d9" not in (out / "acl.json5").read_text()
    assert not (out / "zenoh" / "drone" / "d9.json5").exists()
    unknown = certs("--revoke", "nobody")
    assert unknown.returncode == 2 and "--revoke nobody: no identity" in unknown.stderr
    # Bad input: one clear line naming the file or field, exit 2.
    bad = certs("--drones", str(tmp_path / "missing.json"))
    assert bad.returncode == 2 and "missing.json" in bad.stderr
    (out / "certs" / "fe-1.pem").write_bytes((out / "certs" / "fe-2.pem").read_bytes())
    clash = certs("--compose")
    assert clash.returncode == 2 and "fe-1.pem: holds CN 'aatc-frontend.fe-2'" in clash.stderr


def test_a_secured_cluster_config_names_what_is_missing(tmp_path: Path) -> None:
    from aatc.config import ConfigError
    from aatc.nodes.cluster import ClusterConfig

    base = {"precision": 5, "bbox": [-0.5, 51.3, 0.25, 51.75], "halo_m": 400}
    import json5

    local = Path(__file__).resolve().parents[2] / "deploy" / "cluster.local.json5"
    base["areas"] = json5.loads(local.read_text())["areas"]
    doc = {**base, "routers": ["tcp/127.0.0.1:7611"], "security": {"certs": "nowhere"}}
    cfg = ClusterConfig.from_dict(doc, "c.json5", tmp_path)
    # A secured cluster's tcp/ routers are its tls/ routers.
    assert cfg.routers == ("tls/127.0.0.1:7611",)
    with pytest.raises(ConfigError, match=r"no certificates .*aatc certs"):
        cfg.check_identities()
    write_bundle(tmp_path / "nowhere", Deployment.build({"router-1": []}))
    with pytest.raises(ConfigError, match="no frontend identity named 'fe-1'"):
        cfg.check_identities()
    with pytest.raises(ConfigError, match="are tls/ but the config has no security"):
        ClusterConfig.from_dict({**base, "routers": ["tls/127.0.0.1:7611"]}, "c.json5")
    with pytest.raises(ConfigError, match="security must be"):
        ClusterConfig.from_dict({**doc, "security": {"cert": "x"}}, "c.json5")


def test_cluster_up_issues_the_first_certificates_of_a_secured_config_once(
    tmp_path: Path,
) -> None:
    """``aatc cluster up`` on the shipped (secured) config of a fresh checkout: the empty
    folder gets every node's identity; a folder that holds a deployment is left alone."""
    import json5

    from aatc.commands.cluster import _issue_first_certificates
    from aatc.nodes.cluster import ClusterConfig

    local = Path(__file__).resolve().parents[2] / "deploy" / "cluster.local.json5"
    doc = json5.loads(local.read_text())
    assert doc["security"] == {"certs": "certs-local"}, "the shipped local cluster is secured"
    doc["security"] = {"certs": "fresh"}
    cfg = ClusterConfig.from_dict(doc, "local.json5", tmp_path)
    _issue_first_certificates(cfg)
    cfg.check_identities()  # every router, frontend, member, planner and the operator
    manifest = tmp_path / "fresh" / "identities.json"
    before = manifest.read_bytes()
    key = tmp_path / "fresh" / "keys" / "fe-1.key"
    key_before = key.read_bytes()
    _issue_first_certificates(cfg)
    assert manifest.read_bytes() == before and key.read_bytes() == key_before
