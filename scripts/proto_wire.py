"""Protocol-buffer wire encoding by hand, for seed corpora (scripts/fuzz.sh): no protobuf module."""
import struct


def varint(n):
    out = b""
    while True:
        b = n & 0x7f
        n >>= 7
        out += bytes([b | (0x80 if n else 0)])
        if not n:
            return out


def f_msg(num, payload):
    """A length-delimited field (a message, bytes or a string)."""
    return varint((num << 3) | 2) + varint(len(payload)) + payload


def f_int(num, v):
    """A varint field (int32/int64/uint32/enum/bool; v >= 0)."""
    return varint(num << 3) + varint(v)


def f_dbl(num, v):
    """A double field."""
    return varint((num << 3) | 1) + struct.pack("<d", v)
