"""Where webhooks may go: public addresses only, unless the deployment allows more.

A callback URL is the caller's, and the service POSTs to it from inside the deployment's
network: left unchecked, it reaches loopback, the cloud's metadata service and private
networks (issue 21). A destination is checked twice. At submission its form: http(s),
a host, no user info, and no address literal outside what is allowed. At delivery every
address its host resolves to: each must be public (not loopback, link-local, private,
shared, reserved, multicast or unspecified, IPv4-mapped ones included) or inside
``NAHACO_WEBHOOK_ALLOW``; the connection then goes to the address that was checked
(pinned: no second lookup that could answer differently), with the URL's host as the
``Host`` header and TLS server name, and redirects are not followed.

``NAHACO_WEBHOOK_ALLOW`` lists, comma-separated, host names (exact, case-insensitive) and
networks in CIDR form (``10.0.0.0/8``, ``127.0.0.1/32``, ``::1/128``) a deployment trusts.
"""

from __future__ import annotations

import ipaddress
import socket
from collections.abc import Callable
from dataclasses import dataclass
from urllib.parse import urlsplit, urlunsplit

IPAddress = ipaddress.IPv4Address | ipaddress.IPv6Address
Network = ipaddress.IPv4Network | ipaddress.IPv6Network
Resolver = Callable[[str, int], list[str]]


class RefusedDestination(Exception):
    """A callback URL the service will not send to; the message says why."""


def system_resolver(host: str, port: int) -> list[str]:
    """Every address ``host`` resolves to for TCP."""
    infos = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)
    return list(dict.fromkeys(info[4][0] for info in infos))


def is_public(ip: IPAddress) -> bool:
    if isinstance(ip, ipaddress.IPv6Address) and ip.ipv4_mapped is not None:
        ip = ip.ipv4_mapped
    return ip.is_global and not (ip.is_multicast or ip.is_unspecified or ip.is_reserved or ip.is_loopback
                                 or ip.is_link_local or ip.is_private)


@dataclass(frozen=True)
class Pinned:
    """A checked destination: the URL to connect to (its host replaced by the address),
    the ``Host`` header and the TLS server name to send."""

    url: str
    host_header: str
    server_name: str
    address: str


class Destinations:
    def __init__(self, allow: str | None = None, resolve: Resolver = system_resolver):
        self.hosts: set[str] = set()
        self.networks: list[Network] = []
        for item in (allow or "").split(","):
            item = item.strip()
            if not item:
                continue
            try:
                self.networks.append(ipaddress.ip_network(item, strict=False))
            except ValueError:
                self.hosts.add(item.lower().rstrip("."))
        self.resolve = resolve

    def _allowed(self, ip: IPAddress) -> bool:
        return is_public(ip) or any(ip in net for net in self.networks if net.version == ip.version)

    @staticmethod
    def _parts(url: str) -> tuple[str, str, int]:
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https"):
            raise RefusedDestination("a callback URL is http or https")
        if parts.username is not None or parts.password is not None:
            raise RefusedDestination("a callback URL carries no user name or password")
        try:
            host, port = parts.hostname, parts.port
        except ValueError as exc:  # a port out of range or not a number
            raise RefusedDestination(f"a callback URL's port: {exc}") from None
        if not host:
            raise RefusedDestination("a callback URL names a host")
        return parts.scheme, host.lower().rstrip("."), port or (443 if parts.scheme == "https" else 80)

    def check_form(self, url: str) -> None:
        """At submission: the URL's form, and its host if it is an address literal."""
        _, host, _ = self._parts(url)
        if host in self.hosts:
            return
        try:
            ip = ipaddress.ip_address(host)
        except ValueError:
            if host == "localhost" or host.endswith(".localhost"):
                raise RefusedDestination("callbacks to localhost are not allowed") from None
            return
        if not self._allowed(ip):
            raise RefusedDestination(f"callbacks to {ip} (not a public address) are not allowed")

    def pin(self, url: str) -> Pinned:
        """At delivery: resolve the host, check every address, pin the first."""
        scheme, host, port = self._parts(url)
        self.check_form(url)
        try:
            addresses = [ipaddress.ip_address(host)]  # a literal: checked by check_form
        except ValueError:
            try:
                addresses = [ipaddress.ip_address(a.split("%")[0]) for a in self.resolve(host, port)]
            except (OSError, UnicodeError, ValueError) as exc:
                raise RefusedDestination(f"the callback host {host!r} does not resolve") from exc
        if not addresses:
            raise RefusedDestination(f"the callback host {host!r} does not resolve")
        if host not in self.hosts:
            bad = [a for a in addresses if not self._allowed(a)]
            if bad:
                raise RefusedDestination(f"the callback host {host!r} resolves to {bad[0]}, not a public address")
        ip = addresses[0]
        parts = urlsplit(url)
        literal = f"[{ip}]" if ip.version == 6 else str(ip)
        default = (scheme == "https" and port == 443) or (scheme == "http" and port == 80)
        netloc = literal if default else f"{literal}:{port}"
        host_header = parts.netloc.rsplit("@", 1)[-1]
        return Pinned(urlunsplit((scheme, netloc, parts.path or "/", parts.query, "")), host_header, host, str(ip))
