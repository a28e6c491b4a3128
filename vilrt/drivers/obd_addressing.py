"""OBD-II CAN addressing (ISO 15765-4) for the two id widths.

- 11-bit: functional request 0x7DF, ECU #1 physical request 0x7E0, reply 0x7E8.
- 29-bit: functional request 0x18DB33F1, ECU physical request 0x18DA<ecu>F1, reply 0x18DAF1<ecu>.

Functional requests are single frames by ISO 15765-4, so the ECU side maps a functional request
onto its physical link (``ecu_functional_request_id`` -> ``ecu_address(...).rxid``), and the tester
side sends its requests functionally and listens to one ECU's reply id (single-frame replies: the
logger asks for one PID per request, so no flow control is needed).
"""

from __future__ import annotations

import isotp

ADDRESSING_MODES = ("11bit", "29bit")
FUNCTIONAL_11 = 0x7DF
FUNCTIONAL_29 = 0x18DB33F1
TESTER_29 = 0xF1


def _check(mode: str) -> None:
    if mode not in ADDRESSING_MODES:
        raise ValueError(f"OBD addressing must be one of {ADDRESSING_MODES}, got {mode!r}")


def ecu_address(mode: str, ecu: int) -> isotp.Address:
    """Physical link of the ECU. ``ecu``: 0..7 for 11-bit (0x7E0+ecu / 0x7E8+ecu), the node address for 29-bit."""
    _check(mode)
    if mode == "11bit":
        return isotp.Address(isotp.AddressingMode.Normal_11bits, txid=0x7E8 + ecu, rxid=0x7E0 + ecu)
    return isotp.Address(isotp.AddressingMode.NormalFixed_29bits, source_address=ecu, target_address=TESTER_29)


def ecu_physical_request_id(mode: str, ecu: int) -> int:
    return 0x7E0 + ecu if mode == "11bit" else 0x18DA0000 | (ecu << 8) | TESTER_29


def functional_request_id(mode: str) -> int:
    _check(mode)
    return FUNCTIONAL_11 if mode == "11bit" else FUNCTIONAL_29


def tester_address(mode: str, ecu: int) -> isotp.Address:
    """Tester link: functional requests out, the ECU's replies in."""
    _check(mode)
    if mode == "11bit":
        return isotp.Address(isotp.AddressingMode.Normal_11bits, txid=FUNCTIONAL_11, rxid=0x7E8 + ecu)
    return isotp.Address(isotp.AddressingMode.Normal_29bits, txid=FUNCTIONAL_29, rxid=0x18DAF100 | ecu)


def is_extended(mode: str) -> bool:
    _check(mode)
    return mode == "29bit"
