"""The codec's two exceptions."""

from __future__ import annotations


class ProtocolError(Exception):
    """Base of the protocol's errors."""


class DecodeError(ProtocolError):
    """A peer sent something that is not a valid datagram; the message names what is wrong."""


class EncodeError(ProtocolError):
    """A local bug: a value out of range or a datagram over the size limit."""
