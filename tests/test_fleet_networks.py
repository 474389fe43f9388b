"""sitl.cli's fleet networks: which ground-station ports and system ids a --count gets."""

import pytest

from sitl import cli


def _args(*argv: str):
    return cli.build_parser().parse_args(list(argv))


def test_network_k_is_on_the_udp_port_plus_k_or_the_kth_of_a_list():
    networks, base = cli.fleet_ports(_args("--count", "600", "--udp", "14550:14600", "--api-port-base", "20000"))
    assert networks == [[(14550, 14600)], [(14551, 14601)], [(14552, 14602)]] and base == 20000
    networks, _ = cli.fleet_ports(_args("--count", "300", "--network-size", "100", "--udp", "14550,14560,14570",
                                        "--api-port-base", "20000"))
    assert networks == [[(14550, 0)], [(14560, 0)], [(14570, 0)]]
    networks, _ = cli.fleet_ports(_args("--count", "1000", "--api-port-base", "20000"))
    assert networks == [[(14550 + k, 0)] for k in range(4)]


def test_one_network_keeps_every_udp_port_for_all_its_vehicles():
    networks, _ = cli.fleet_ports(_args("--count", "10", "--udp", "14550", "--udp", "14560", "--api-port-base", "20000"))
    assert networks == [[(14550, 0), (14560, 0)]]


@pytest.mark.parametrize("argv, sysid", [
    (("--count", "300"), 1),
    (("--count", "300", "--network-size", "150", "--sysid", "105"), 105),
    (("--count", "4", "--sysid", "251"), 251),
])
def test_the_first_system_id_of_each_network(argv, sysid):
    assert cli.first_sysid(_args(*argv)) == sysid


@pytest.mark.parametrize("argv, flag", [
    (("--count", "300", "--network-size", "150", "--sysid", "106"), "--network-size"),
    (("--count", "5", "--sysid", "251"), "--count"),
])
def test_a_network_that_would_need_id_255_names_the_flag(argv, flag):
    with pytest.raises(ValueError, match=f"argument {flag}"):
        cli.first_sysid(_args(*argv))
