"""SROS2 policies as DDS topic grants: what each enclave may publish and subscribe.

A policy (SROS2 format 0.2.0) names, per enclave, the ROS topics and services of its node.
DDS-Security grants DDS topics, so each ROS name is mangled as rmw_fastrtps does: a topic
``/a/b`` is ``rt/a/b``; a service ``/s`` is a request topic ``rq/sRequest`` and a reply topic
``rr/sReply`` (the server subscribes to the first and publishes the second, a client the
opposite). ``~/x`` is the node's private name, ``x`` is resolved in the profile's namespace.
Only ALLOW rules are read: every grant ends in ``<default>DENY</default>``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from importlib import resources
from pathlib import Path
from typing import NamedTuple

DEFAULT_POLICY = "policy.xml"
# rmw_fastrtps publishes the ROS graph on this DDS topic; every participant needs it
ROS_DISCOVERY_TOPIC = "ros_discovery_info"
_SECTIONS = {"topics": "topic", "services": "service"}
_MODES = ("publish", "subscribe", "request", "reply")


class PolicyError(ValueError):
    """A policy file that cannot be read, or an element this package does not grant."""


class Grants(NamedTuple):
    """DDS topics an enclave may publish and subscribe (``rt/``, ``rq/``, ``rr/`` names)."""

    publish: frozenset[str]
    subscribe: frozenset[str]

    def __or__(self, other: Grants) -> Grants:
        return Grants(self.publish | other.publish, self.subscribe | other.subscribe)


def default_policy() -> Path:
    """The least-privilege policy shipped with the package (share/adhesion_sensor/security)."""
    return Path(str(resources.files("adhesion_sensor.security") / DEFAULT_POLICY))


def resolve(name: str, namespace: str, node: str) -> str:
    """Fully qualified ROS name of ``name`` (absolute, ``~/`` private, or relative)."""
    prefix = namespace.rstrip("/") + "/"
    if name.startswith("/"):
        return name
    if name.startswith("~"):
        return prefix + node + name[1:]
    return prefix + name


def topic_grants(published: set[str], subscribed: set[str]) -> Grants:
    """Grants of a node publishing and subscribing these ROS topics."""
    return Grants(frozenset("rt" + t for t in published), frozenset("rt" + t for t in subscribed))


def service_grants(served: set[str], called: set[str]) -> Grants:
    """Grants of a node serving ``served`` and calling ``called`` (ROS service names)."""
    return Grants(
        frozenset({f"rr{s}Reply" for s in served} | {f"rq{s}Request" for s in called}),
        frozenset({f"rq{s}Request" for s in served} | {f"rr{s}Reply" for s in called}))


def _profile_grants(profile: ElementTree.Element, source: str) -> Grants:
    namespace = profile.get("ns", "/")
    node = profile.get("node")
    if not node:
        raise PolicyError(f"{source}: a <profile> without a node attribute")
    names = {mode: set() for mode in _MODES}
    for section in profile:
        item = _SECTIONS.get(section.tag)
        if item is None:
            raise PolicyError(f"{source}: <{section.tag}> in the profile of {node}: only "
                              "<topics> and <services> are granted")
        for mode, value in section.attrib.items():
            if value != "ALLOW":
                raise PolicyError(f"{source}: {mode}=\"{value}\" in the profile of {node}: "
                                  "only ALLOW rules (everything else is denied)")
            if mode not in _MODES or (item == "topic") != (mode in _MODES[:2]):
                raise PolicyError(f"{source}: <{section.tag} {mode}=...> is not a rule")
            names[mode] |= {resolve(e.text.strip(), namespace, node)
                            for e in section.iter(item)}
    return (topic_grants(names["publish"], names["subscribe"])
            | service_grants(names["reply"], names["request"]))


def load_policy(path: str | Path | None = None) -> dict[str, Grants]:
    """Enclave path -> Grants of the policy at ``path`` (default: the shipped policy)."""
    path = Path(path) if path is not None else default_policy()
    try:
        root = ElementTree.parse(path).getroot()
    except (OSError, ElementTree.ParseError) as error:
        raise PolicyError(f"{path}: cannot read the policy: {error}") from error
    if root.tag != "policy" or root.find("enclaves") is None:
        raise PolicyError(f"{path}: not an SROS2 policy (<policy><enclaves>...)")
    enclaves: dict[str, Grants] = {}
    for enclave in root.find("enclaves").iter("enclave"):
        name = enclave.get("path", "")
        if not name.startswith("/") or name in enclaves:
            raise PolicyError(f"{path}: enclave path '{name}' missing, relative or repeated")
        grants = Grants(frozenset(), frozenset())
        for profile in enclave.iter("profile"):
            grants |= _profile_grants(profile, str(path))
        enclaves[name] = grants
    if not enclaves:
        raise PolicyError(f"{path}: the policy has no enclave")
    return enclaves
