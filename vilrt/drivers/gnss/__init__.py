"""GNSS / INS receiver drivers: byte transports, protocol codecs and the epoch assembler.

The pipeline of one receiver: a transport (`transport.py`: serial via pyserial, TCP client, UDP)
delivers bytes; a `StreamDecoder` (`framing.py`) cuts them into frames of any of its codecs
(`nmea.py` NMEA 0183 via pynmea2, `ubx.py` u-blox UBX via pyubx2) and turns each frame into
`Observation`s (`epoch.py`); an `EpochAssembler` merges the observations of one receiver epoch;
`solution.py` turns an epoch into the `sensors.rtk` / `sensors.ins` record (WGS-84 -> local ENU
with `geodesy.py`, lever arm, plausibility gates). Every bad input is a counted drop by kind
(`DropCounter`), never an exception out of the driver. A vendor binary protocol is one more codec
module (see `framing.Codec`).
"""
