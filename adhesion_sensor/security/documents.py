"""The DDS-Security governance and permissions documents (OMG DDS-Security 1.1, 9.4).

Governance (the same for every enclave, as SROS2 writes it): no unauthenticated participant,
join access control, discovery and liveliness encrypted, RTPS messages signed, every topic
with read and write access control and encrypted data and metadata. Permissions: one grant
per enclave, subject ``CN=<enclave>``, the validity of its certificate, one allow rule with
its policy grants plus ``ros_discovery_info``, and ``DENY`` for everything else.
"""

from __future__ import annotations

import datetime
import xml.etree.ElementTree as ElementTree

from adhesion_sensor.security.policy import ROS_DISCOVERY_TOPIC, Grants

_XSI = "http://www.w3.org/2001/XMLSchema-instance"
_SCHEMA = "http://www.omg.org/spec/DDS-SECURITY/20170901/omg_shared_ca_{}.xsd"
_TOPIC_RULE = {
    "topic_expression": "*",
    "enable_discovery_protection": "true",
    "enable_liveliness_protection": "true",
    "enable_read_access_control": "true",
    "enable_write_access_control": "true",
    "metadata_protection_kind": "ENCRYPT",
    "data_protection_kind": "ENCRYPT",
}
_DOMAIN_RULE = {
    "allow_unauthenticated_participants": "false",
    "enable_join_access_control": "true",
    "discovery_protection_kind": "ENCRYPT",
    "liveliness_protection_kind": "ENCRYPT",
    "rtps_protection_kind": "SIGN",
}


def _root(kind: str) -> ElementTree.Element:
    ElementTree.register_namespace("xsi", _XSI)
    return ElementTree.Element("dds", {f"{{{_XSI}}}noNamespaceSchemaLocation":
                                       _SCHEMA.format(kind)})


def _fields(parent: ElementTree.Element, values: dict[str, str]) -> None:
    for tag, text in values.items():
        ElementTree.SubElement(parent, tag).text = text


def _domains(parent: ElementTree.Element, domain_id: int) -> None:
    ElementTree.SubElement(ElementTree.SubElement(parent, "domains"), "id").text = str(domain_id)


def _bytes(root: ElementTree.Element) -> bytes:
    ElementTree.indent(root)
    return ElementTree.tostring(root, encoding="UTF-8", xml_declaration=True) + b"\n"


def governance_document(domain_id: int) -> bytes:
    """governance.xml for ``domain_id``."""
    root = _root("governance")
    rule = ElementTree.SubElement(ElementTree.SubElement(root, "domain_access_rules"),
                                  "domain_rule")
    _domains(rule, domain_id)
    _fields(rule, _DOMAIN_RULE)
    _fields(ElementTree.SubElement(ElementTree.SubElement(rule, "topic_access_rules"),
                                   "topic_rule"), _TOPIC_RULE)
    return _bytes(root)


def _topics(rule: ElementTree.Element, mode: str, topics: frozenset[str]) -> None:
    if topics:
        listed = ElementTree.SubElement(ElementTree.SubElement(rule, mode), "topics")
        for topic in sorted(topics):
            ElementTree.SubElement(listed, "topic").text = topic


def _timestamp(moment: datetime.datetime) -> str:
    return moment.astimezone(datetime.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S")


def permissions_document(enclave: str, grants: Grants, domain_id: int,
                         not_before: datetime.datetime, not_after: datetime.datetime) -> bytes:
    """permissions.xml of ``enclave``: exactly ``grants`` (plus ROS discovery), valid over the
    interval of the enclave's certificate."""
    root = _root("permissions")
    grant = ElementTree.SubElement(ElementTree.SubElement(root, "permissions"), "grant",
                                   {"name": enclave})
    ElementTree.SubElement(grant, "subject_name").text = f"CN={enclave}"
    _fields(ElementTree.SubElement(grant, "validity"),
            {"not_before": _timestamp(not_before), "not_after": _timestamp(not_after)})
    rule = ElementTree.SubElement(grant, "allow_rule")
    _domains(rule, domain_id)
    discovery = frozenset({ROS_DISCOVERY_TOPIC})
    _topics(rule, "publish", grants.publish | discovery)
    _topics(rule, "subscribe", grants.subscribe | discovery)
    ElementTree.SubElement(grant, "default").text = "DENY"
    return _bytes(root)


def read_permissions(document: bytes) -> tuple[str, Grants, set[str], str]:
    """(subject, Grants without ROS discovery, domain ids, default) of a permissions document
    with one grant (as ``permissions_document`` writes); ValueError otherwise."""
    root = ElementTree.fromstring(document)
    grants = root.findall("permissions/grant")
    if len(grants) != 1:
        raise ValueError(f"{len(grants)} grants (one expected)")
    grant = grants[0]
    if grant.find("deny_rule") is not None:
        raise ValueError("a deny rule (only allow rules are written)")
    topics = {mode: frozenset(t.text for t in grant.iterfind(f"allow_rule/{mode}/topics/topic"))
              - {ROS_DISCOVERY_TOPIC} for mode in ("publish", "subscribe")}
    domains = {d.text for d in grant.iterfind("allow_rule/domains/id")}
    return (grant.findtext("subject_name", ""), Grants(topics["publish"], topics["subscribe"]),
            domains, grant.findtext("default", ""))
