"""The bus factory opens any python-can interface from config; receive filters work (both id widths)."""

import can
import pytest

from vilrt.drivers.canbus import CanBusParams, can_filters, drain, open_bus


def test_filters_both_id_widths():
    base = dict(interface="virtual", channel="vilrt-factory-filters")
    rx = open_bus(
        CanBusParams(
            **base, filter_ids=(0x7E8, 0x18DAF100), filter_masks=(0x7F8, 0x1FFFFF00), filter_extended=(False, True)
        )
    )
    tx = open_bus(CanBusParams(**base))
    try:
        sent = [
            can.Message(arbitration_id=0x7E8, data=b"a", is_extended_id=False),
            can.Message(arbitration_id=0x7EF, data=b"b", is_extended_id=False),
            can.Message(arbitration_id=0x7E0, data=b"c", is_extended_id=False),  # mask 0x7F8 keeps 0x7E8..0x7EF
            can.Message(arbitration_id=0x7E8, data=b"d", is_extended_id=True),  # wrong width
            can.Message(arbitration_id=0x18DAF110, data=b"e", is_extended_id=True),
            can.Message(arbitration_id=0x18DB33F1, data=b"f", is_extended_id=True),
        ]
        for m in sent:
            tx.send(m)
        got = [bytes(m.data) for m in drain(rx)]
        assert got == [b"a", b"b", b"e"]  # in order
    finally:
        rx.shutdown()
        tx.shutdown()


def test_filter_tuples_must_match():
    with pytest.raises(ValueError):
        can_filters(CanBusParams(filter_ids=(1, 2), filter_masks=(0x7FF,)))
    assert can_filters(CanBusParams()) is None


def test_unknown_interface_is_a_startup_error():
    with pytest.raises(can.CanInterfaceNotImplementedError):
        open_bus(CanBusParams(interface="no-such-interface", channel="x"))
