"""The frame checksum (hw/README.md, "Checksum"): CRC-8/SAE-J1850 over the 11-bit frame ID
(low byte, high byte) and then data bytes 0..6, in byte 7 of every frame.

Parameters: poly 0x1D (x^8+x^4+x^3+x^2+1), init 0xFF, xor-out 0xFF, not
reflected; the catalogue check value of b"123456789" is 0x4B.
"""

from __future__ import annotations

from .frames import CHECKSUM_BYTE

#: CRC-8/SAE-J1850 parameters (poly x^8+x^4+x^3+x^2+1, not reflected).
CRC8_POLY = 0x1D
CRC8_INIT = 0xFF
CRC8_XOR_OUT = 0xFF
#: The catalogue check value: CRC-8/SAE-J1850 of b"123456789".
CRC8_CHECK_VALUE = 0x4B


def _crc8_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ CRC8_POLY) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


_CRC8_TABLE = _crc8_table()


def crc8_sae_j1850(data: bytes | bytearray, crc: int = CRC8_INIT, *, final: bool = True) -> int:
    """CRC-8/SAE-J1850 of ``data`` (table-driven).  ``crc8_sae_j1850(b"123456789") == 0x4B``.

    With ``final=False`` the running register is returned without the final xor,
    so a computation can continue from it (``crc=...``).
    """
    table = _CRC8_TABLE
    for b in data:
        crc = table[crc ^ b]
    return crc ^ CRC8_XOR_OUT if final else crc


def _id_bytes(frame_id: int) -> bytes:
    """The 11-bit frame ID as folded into the checksum: low byte, then high byte (bits 8-10)."""
    return bytes((frame_id & 0xFF, (frame_id >> 8) & 0x07))


def crc8_frame(frame_id: int, data: bytes | bytearray) -> int:
    """The checksum of a frame (hw/README.md, "Checksum"): CRC-8/SAE-J1850 over the
    frame ID (low byte, high byte) followed by data bytes 0..6."""
    crc = crc8_sae_j1850(_id_bytes(frame_id), final=False)
    return crc8_sae_j1850(bytes(data[:CHECKSUM_BYTE]), crc)
