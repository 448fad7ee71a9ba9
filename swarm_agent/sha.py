"""sha256 without loading OpenSSL.

``hashlib`` pulls in OpenSSL's libcrypto (~4 MiB resident in every robot process) just for
the library's content hashes and feature keys; CPython's built-in sha256 gives the same digests.
"""

from __future__ import annotations

__all__ = ["sha256"]

from typing import TYPE_CHECKING

if TYPE_CHECKING:  # the private modules have no stubs; they make the same objects as hashlib's
    from hashlib import sha256
else:
    try:  # CPython 3.11
        from _sha256 import sha256
    except ImportError:  # pragma: no cover - CPython 3.12+ / other interpreters
        try:
            from _sha2 import sha256
        except ImportError:
            from hashlib import sha256
