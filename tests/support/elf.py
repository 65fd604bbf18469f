"""A small reader of ELF shared objects: dynamic symbols with their versions, RPATH.

Enough to check an FMU binary without binutils (``objdump -T``, ``readelf -d``): 64-bit
little-endian ELF (x86_64, aarch64). Reads the section headers, ``.dynsym`` /
``.dynstr``, ``.gnu.version`` (versym), ``.gnu.version_r`` (verneed) and ``.dynamic``.
"""

from __future__ import annotations

import struct
from dataclasses import dataclass
from pathlib import Path

__all__ = ["DynamicSymbol", "ElfInfo", "read_elf"]

_SHT_DYNSYM = 11
_SHT_DYNAMIC = 6
_SHT_GNU_VERSYM = 0x6FFFFFFF
_SHT_GNU_VERNEED = 0x6FFFFFFE
_DT_NULL, _DT_RPATH, _DT_RUNPATH = 0, 15, 29
_SHN_UNDEF = 0


@dataclass(frozen=True)
class DynamicSymbol:
    name: str
    version: str | None     # "GLIBC_2.2.5" for a needed symbol, None if unversioned
    defined: bool           # exported by this object (False: needed from another)


@dataclass(frozen=True)
class ElfInfo:
    symbols: list[DynamicSymbol]
    rpath: list[str]        # DT_RPATH entries
    runpath: list[str]      # DT_RUNPATH entries

    def needed_versions(self, prefix: str = "GLIBC_") -> dict[str, str]:
        """Undefined symbols needed at a version starting with ``prefix``: name -> version."""
        return {s.name: s.version for s in self.symbols
                if not s.defined and s.version and s.version.startswith(prefix)}

    def exported(self) -> set[str]:
        return {s.name for s in self.symbols if s.defined}


def _cstr(blob: bytes, offset: int) -> str:
    end = blob.index(b"\0", offset)
    return blob[offset:end].decode()


def read_elf(path: str | Path) -> ElfInfo:
    data = Path(path).read_bytes()
    if data[:4] != b"\x7fELF" or data[4] != 2 or data[5] != 1:
        raise ValueError(f"{path}: not a 64-bit little-endian ELF file")
    (e_shoff,) = struct.unpack_from("<Q", data, 0x28)
    e_shentsize, e_shnum = struct.unpack_from("<HH", data, 0x3A)
    sections = []
    for i in range(e_shnum):
        (name, typ, _flags, _addr, offset, size, link, _info, _align,
         entsize) = struct.unpack_from("<IIQQQQIIQQ", data, e_shoff + i * e_shentsize)
        sections.append((typ, offset, size, link, entsize))

    def section(typ):
        return next((s for s in sections if s[0] == typ), None)

    dynsym = section(_SHT_DYNSYM)
    _t, sym_off, sym_size, strtab_index, sym_ent = dynsym
    strtab = sections[strtab_index]
    dynstr = data[strtab[1]:strtab[1] + strtab[2]]

    # version index -> name, from the needed versions (verneed)
    names = {}
    vn = section(_SHT_GNU_VERNEED)
    if vn is not None:
        at = vn[1]
        while True:
            _ver, cnt, _file, aux, nxt = struct.unpack_from("<HHIII", data, at)
            a = at + aux
            for _ in range(cnt):
                _hash, _flags, other, vna_name, vna_next = struct.unpack_from("<IHHII", data, a)
                names[other] = _cstr(dynstr, vna_name)
                a += vna_next
            if nxt == 0:
                break
            at += nxt
    versym = section(_SHT_GNU_VERSYM)

    symbols = []
    for k in range(sym_size // sym_ent):
        st_name, _info, _other, st_shndx, _value, _size = struct.unpack_from(
            "<IBBHQQ", data, sym_off + k * sym_ent)
        if k == 0 or st_name == 0:
            continue
        version = None
        if versym is not None:
            (idx,) = struct.unpack_from("<H", data, versym[1] + 2 * k)
            version = names.get(idx & 0x7FFF)
        symbols.append(DynamicSymbol(_cstr(dynstr, st_name), version, st_shndx != _SHN_UNDEF))

    rpath, runpath = [], []
    dyn = section(_SHT_DYNAMIC)
    if dyn is not None:
        for at in range(dyn[1], dyn[1] + dyn[2], 16):
            tag, val = struct.unpack_from("<qQ", data, at)
            if tag == _DT_NULL:
                break
            if tag == _DT_RPATH:
                rpath += _cstr(dynstr, val).split(":")
            elif tag == _DT_RUNPATH:
                runpath += _cstr(dynstr, val).split(":")
    return ElfInfo(symbols, rpath, runpath)
