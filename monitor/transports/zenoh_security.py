"""zenoh TLS, mutual TLS and access control, as zenoh configuration fragments.

Nothing home-made: zenoh's own TLS link (rustls) authenticates, and its access-control interceptor
(zenoh manual, "Access Control", 1.x config) filters messages by the certificate common name of the remote
end. This module only turns our configuration into zenoh's keys:

- ``transport/link/tls``: ``root_ca_certificate``; ``listen_certificate``/``listen_private_key`` for the end
  that listens; ``connect_certificate``/``connect_private_key`` for the end that connects; ``enable_mtls``.
- ``access_control`` on the router (or listening peer): default deny; each gateway (certificate CN) may put
  and declare liveliness and queryables only under its own site's keys ``plant/<site>/**``; subscribers may
  only read (declare subscribers, send queries, receive puts and replies).

Checked on loopback (tests/monitor/transports/test_zenoh_security.py): a client without a certificate from the CA is
refused at open; a gateway's put outside its site is dropped by the router.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterable

from simulator.errors import InputError


def tls_link_config(
    *,
    ca: str | Path,
    cert: str | Path | None = None,
    key: str | Path | None = None,
    listen: bool = False,
    mutual: bool = True,
    verify_name: bool = True,
) -> dict:
    """The ``transport/link/tls`` object for one zenoh session.

    Parameters
    ----------
    ca : path
        PEM file of the certificate authority both ends trust.
    cert, key : path, optional
        This end's PEM certificate and private key; required when listening or when ``mutual``.
    listen : bool
        True for the end that listens (router or listening peer): the pair is its server identity.
    mutual : bool
        Require certificates from both ends (mTLS).
    verify_name : bool
        Check the server certificate's name against the endpoint's host (turn off only for tests whose
        certificates name 127.0.0.1 by IP and are reached by name, or the reverse).
    """
    for label, path in (("CA certificate", ca), ("certificate", cert), ("private key", key)):
        if path is not None and not Path(path).is_file():
            raise InputError(f"TLS {label} {str(path)!r} does not exist")
    if (listen or mutual) and (cert is None or key is None):
        raise InputError("TLS needs this end's certificate and private key (listening, or mutual TLS)")
    out: dict = {"root_ca_certificate": str(ca), "enable_mtls": bool(mutual), "verify_name_on_connect": bool(verify_name)}
    if cert is not None and key is not None:
        side = "listen" if listen else "connect"
        out[f"{side}_certificate"] = str(cert)
        out[f"{side}_private_key"] = str(key)
    return out


def site_acl(gateways: dict[str, str], readers: Iterable[str], *, prefix: str = "plant") -> dict:
    """The ``access_control`` object for a router: each gateway writes only under its own site.

    Parameters
    ----------
    gateways : dict
        Certificate common name of each gateway → its site id (``{"gw-north-1": "north"}``).
    readers : iterable of str
        Certificate common names allowed to subscribe to and query everything under ``prefix``.
    """
    rules: list[dict] = []
    subjects: list[dict] = []
    policies: list[dict] = []
    for cn, site in sorted(gateways.items()):
        rid, sid = f"write-{site}-{cn}", f"gateway-{cn}"
        rules.append({
            "id": rid, "permission": "allow", "flows": ["ingress", "egress"],
            "messages": ["put", "delete", "declare_queryable", "reply", "query", "liveliness_token",
                         "declare_subscriber", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [f"{prefix}/{site}/**"],
        })
        # Interest flowing *to* the gateway (readers' subscriptions and queries, e.g. plant/**/alert or
        # plant/**/status) is declared with wildcards wider than the site: without this rule the router
        # withholds those declarations and queries from the gateway, which then has nobody to publish to.
        iid = f"interest-{site}-{cn}"
        rules.append({
            "id": iid, "permission": "allow", "flows": ["egress"],
            "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [f"{prefix}/**"],
        })
        subjects.append({"id": sid, "cert_common_names": [cn]})
        policies.append({"rules": [rid, iid], "subjects": [sid]})
    reader_cns = sorted(set(readers))
    if reader_cns:
        # Readers may ask (ingress: subscribe, query) and be told (egress: puts, replies), never write.
        rules.append({
            "id": "readers-ask", "permission": "allow", "flows": ["ingress"],
            "messages": ["declare_subscriber", "query", "declare_liveliness_subscriber", "liveliness_query"],
            "key_exprs": [f"{prefix}/**"],
        })
        rules.append({
            "id": "readers-told", "permission": "allow", "flows": ["egress"],
            "messages": ["put", "delete", "reply", "liveliness_token"],
            "key_exprs": [f"{prefix}/**"],
        })
        subjects.append({"id": "readers", "cert_common_names": reader_cns})
        policies.append({"rules": ["readers-ask", "readers-told"], "subjects": ["readers"]})
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}
