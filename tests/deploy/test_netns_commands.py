"""The commands deploy/netns.py runs for a lossy host and a cut link, without running them (no
root needed): the nftables tables, chains and rules, exactly."""

from __future__ import annotations

import shlex

import pytest

from deploy import netns

NFT = [
    "ip netns exec fmT-2 nft add table inet formations",
    "ip netns exec fmT-2 nft add chain inet formations out '{ type filter hook output priority 0 ; }'",
    "ip netns exec fmT-2 nft add rule inet formations out oifname fmTn2 numgen random mod 100 '<' 25 drop",
    "ip netns exec fmT-2 nft add table inet formations_cut",
    "ip netns exec fmT-2 nft add chain inet formations_cut in '{ type filter hook input priority -10 ; }'",
    "ip netns exec fmT-2 nft add rule inet formations_cut in iifname '!=' lo drop",
    "ip netns exec fmT-2 nft add chain inet formations_cut out '{ type filter hook output priority -10 ; }'",
    "ip netns exec fmT-2 nft add rule inet formations_cut out oifname '!=' lo drop",
    "ip netns exec fmT-2 nft delete table inet formations_cut",
]
"""The nft commands, as shell lines."""


def test_a_lossy_host_and_a_cut_link_run_these_nft_commands(monkeypatch: pytest.MonkeyPatch) -> None:
    ran: list[list[str]] = []
    monkeypatch.setattr(netns, "_run", lambda *argv: ran.append(list(argv)))
    namespaces = netns.NetworkNamespaces(loss=0.25, tag="fmT", subnet=123)
    assert namespaces.add_host("robot-1") == ("fmT-2", "10.77.123.2")
    namespaces.cut("robot-1")
    namespaces.restore("robot-1")
    assert [argv for argv in ran if "nft" in argv] == [shlex.split(line) for line in NFT]
    assert ["ip", "netns", "exec", "fmT-2", "ip", "link", "set", "lo", "up"] in ran
