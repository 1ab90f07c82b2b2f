"""Where webhooks may go (issue 21): no test here opens a connection. A stub resolver
answers for host names; refused addresses are refused before any connect."""

from __future__ import annotations

import pytest

from service.runtime.destinations import Destinations, RefusedDestination

INTERNAL = ["127.0.0.1", "127.8.9.10", "10.1.2.3", "172.16.0.9", "192.168.1.1", "169.254.169.254", "100.64.0.1",
            "0.0.0.0", "224.0.0.251", "255.255.255.255", "::1", "fe80::1", "fc00::1", "ff02::1", "::ffff:127.0.0.1",
            "::ffff:169.254.169.254", "::"]


def _resolver(answers: dict[str, list[str]]):
    def resolve(host: str, port: int) -> list[str]:
        if host not in answers:
            raise OSError(f"unknown host {host}")
        return answers[host]

    return resolve


@pytest.mark.parametrize("address", INTERNAL)
def test_address_literals_that_are_not_public_are_refused_at_once(address):
    host = f"[{address}]" if ":" in address else address
    with pytest.raises(RefusedDestination, match="not a public address"):
        Destinations(resolve=_resolver({})).check_form(f"http://{host}:8080/hook")


@pytest.mark.parametrize("address", INTERNAL)
def test_names_that_resolve_inside_are_refused(address):
    dest = Destinations(resolve=_resolver({"hooks.example.com": ["93.184.215.14", address]}))
    dest.check_form("https://hooks.example.com/x")  # the form is fine: the name is checked when sent
    with pytest.raises(RefusedDestination, match="not a public address"):
        dest.pin("https://hooks.example.com/x")


@pytest.mark.parametrize("url", ["ftp://example.com/x", "http://user:pw@example.com/x", "http:///x",
                                 "http://localhost:8000/x", "http://api.localhost/x", "http://example.com:99999/"])
def test_bad_forms_are_refused(url):
    with pytest.raises(RefusedDestination):
        Destinations(resolve=_resolver({})).check_form(url)


def test_a_public_name_is_pinned_to_the_address_checked():
    dest = Destinations(resolve=_resolver({"hooks.example.com": ["93.184.215.14"]}))
    pinned = dest.pin("https://Hooks.Example.com/wms/hook?x=1")
    assert pinned.url == "https://93.184.215.14/wms/hook?x=1"
    assert (pinned.host_header, pinned.server_name, pinned.address) == ("Hooks.Example.com", "hooks.example.com",
                                                                        "93.184.215.14")
    v6 = Destinations(resolve=_resolver({"h6.example.com": ["2606:4700::6810:85e5"]})).pin("http://h6.example.com:81/")
    assert v6.url == "http://[2606:4700::6810:85e5]:81/" and v6.host_header == "h6.example.com:81"


def test_a_name_that_does_not_resolve_is_refused():
    with pytest.raises(RefusedDestination, match="does not resolve"):
        Destinations(resolve=_resolver({})).pin("https://nowhere.example.com/")


def test_the_allow_list_admits_named_hosts_and_networks():
    dest = Destinations("10.20.0.0/16, hooks.internal ,::1/128",
                        resolve=_resolver({"hooks.internal": ["192.168.7.7"], "wms.corp": ["10.20.3.4"],
                                           "other.corp": ["10.21.0.1"]}))
    assert dest.pin("http://hooks.internal/h").address == "192.168.7.7"
    assert dest.pin("http://wms.corp/h").address == "10.20.3.4"
    assert dest.pin("http://[::1]:9000/h").url == "http://[::1]:9000/h"
    with pytest.raises(RefusedDestination):
        dest.pin("http://other.corp/h")
    with pytest.raises(RefusedDestination):
        dest.check_form("http://127.0.0.1/h")
