"""The LAMMPS data file of an exported scene, written and read back.

One atom per bead (a rigid body's inertia frame is this package's device, not a bead: it is
not written), in this package's particle order, as ``atom_style mdpd`` (``id type rho x y z
ix iy iz``) or, where bonds or rigid bodies need molecule IDs, ``atom_style hybrid bond mdpd``
(``id type x y z mol rho ix iy iz``).  Positions are wrapped into the box with image flags, so
that chains and bodies stay whole for LAMMPS (``fix rigid`` finds a body's centre from the
unwrapped positions); numbers are written with 17 significant digits, which reads back to the
same float64.  :func:`read_data` reads what :func:`write_data` writes (the test that the export
is faithful uses it), not every data file LAMMPS accepts.
"""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from ..errors import InputError

__all__ = ["LammpsData", "read_data", "write_data"]

_EXACT = "%.17g"


@dataclass
class LammpsData:
    """A data file's contents, atoms in ID order (IDs 1..N).

    ``types`` are LAMMPS type numbers (1-based; ``type_names[t - 1]`` names type t),
    ``molecules`` the molecule IDs (None for ``atom_style mdpd``), ``positions`` wrapped into
    the box with ``images`` the image flags, ``bonds`` rows (bond type, atom ID, atom ID).
    """

    title: str
    box_lengths: np.ndarray
    type_names: list[str]
    masses: np.ndarray
    types: np.ndarray
    positions: np.ndarray
    images: np.ndarray
    velocities: np.ndarray
    molecules: np.ndarray | None = None
    bonds: np.ndarray | None = None
    bond_types: int = 0
    triclinic: bool = False  # a sheared scene's box: tilt factors xy xz yz (0 at step 0)

    @property
    def unwrapped(self) -> np.ndarray:
        """Positions with the image flags applied (chains and bodies whole)."""
        return self.positions + self.images * self.box_lengths

    @property
    def atom_style(self) -> str:
        return "mdpd" if self.molecules is None else "hybrid bond mdpd"


def wrap(positions: np.ndarray, box_lengths: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Positions in [0, L) and the integer image flags that restore them."""
    images = np.floor(positions / box_lengths)
    wrapped = positions - images * box_lengths
    over = wrapped >= box_lengths  # a value just below an image boundary can round onto it
    wrapped[over] -= np.broadcast_to(box_lengths, wrapped.shape)[over]
    images[over] += 1
    return wrapped, images.astype(np.int64)


def write_data(path: str | os.PathLike, data: LammpsData) -> None:
    """Write ``data`` as a LAMMPS data file (``read_data``)."""
    n = len(data.types)
    ids = np.arange(1, n + 1)
    rho = np.zeros(n)  # mdpd's local density: unused by pair dpd, required by the atom style
    with open(path, "w") as out:
        out.write(f"{data.title}\n\n{n} atoms\n{len(data.type_names)} atom types\n")
        if data.molecules is not None:
            n_bonds = 0 if data.bonds is None else len(data.bonds)
            out.write(f"{n_bonds} bonds\n{data.bond_types} bond types\n")
        out.write("\n")
        for axis, length in zip("xyz", data.box_lengths, strict=True):
            out.write(f"0 {float(length)!r} {axis}lo {axis}hi\n")
        if data.triclinic:  # fix deform tilts it: LAMMPS needs a triclinic box from the start
            out.write("0.0 0.0 0.0 xy xz yz\n")
        out.write("\nMasses\n\n")
        for k, (name, mass) in enumerate(zip(data.type_names, data.masses, strict=True)):
            out.write(f"{k + 1} {float(mass)!r}  # {name}\n")
        x, image = data.positions, data.images
        if data.molecules is None:
            out.write("\nAtoms  # mdpd\n\n")
            columns = [ids, data.types, rho, x[:, 0], x[:, 1], x[:, 2]]
            formats = ["%d", "%d", "%g", _EXACT, _EXACT, _EXACT]
        else:
            out.write("\nAtoms  # hybrid\n\n")
            columns = [ids, data.types, x[:, 0], x[:, 1], x[:, 2], data.molecules, rho]
            formats = ["%d", "%d", _EXACT, _EXACT, _EXACT, "%d", "%g"]
        columns += [image[:, 0], image[:, 1], image[:, 2]]
        formats += ["%d"] * 3
        _rows(out, columns, formats)
        out.write("\nVelocities\n\n")
        v = data.velocities
        _rows(out, [ids, v[:, 0], v[:, 1], v[:, 2]], ["%d", _EXACT, _EXACT, _EXACT])
        if data.bonds is not None and len(data.bonds):
            out.write("\nBonds\n\n")
            bonds = np.asarray(data.bonds)
            _rows(out, [np.arange(1, len(bonds) + 1), *bonds.T], ["%d"] * 4)


def _rows(out, columns, formats) -> None:
    table = np.empty((len(columns[0]), len(columns)), dtype=object)
    for k, column in enumerate(columns):
        table[:, k] = column
    np.savetxt(out, table, fmt=" ".join(formats))


def read_data(path: str | os.PathLike) -> LammpsData:
    """Read a data file written by :func:`write_data`."""
    with open(path) as handle:
        lines = handle.read().splitlines()
    title = lines[0]
    header: dict[str, str] = {}
    sections: dict[str, list[str]] = {}
    current = None
    style = ""
    for line in lines[1:]:
        text = line.split("#", 1)[0].strip()
        name = text.split()[0] if text else ""
        if name in ("Masses", "Atoms", "Velocities", "Bonds"):
            current = name
            sections[current] = []
            if name == "Atoms":
                style = line.split("#", 1)[1].strip() if "#" in line else ""
            continue
        if current is None:
            if text:
                words = text.split()
                key = " ".join(w for w in words if not _number(w))
                header[key] = " ".join(w for w in words if _number(w))
        elif line.strip():
            sections[current].append(line)
    n = int(header["atoms"])
    box = np.array([float(header[f"{a}lo {a}hi"].split()[1]) for a in "xyz"])
    names, masses = [], []
    for line in sections["Masses"]:
        values, _, comment = line.partition("#")
        masses.append(float(values.split()[1]))
        names.append(comment.strip())
    atoms = np.array([line.split() for line in sections["Atoms"]], dtype=float)
    atoms = atoms[np.argsort(atoms[:, 0])]
    if style == "mdpd":
        positions, molecules = atoms[:, 3:6], None
    else:
        positions, molecules = atoms[:, 2:5], atoms[:, 5].astype(np.int64)
    velocities = np.array([line.split() for line in sections["Velocities"]], dtype=float)
    velocities = velocities[np.argsort(velocities[:, 0])]
    bonds = None
    if "Bonds" in sections:
        bonds = np.array([line.split()[1:] for line in sections["Bonds"]], dtype=np.int64)
    if len(atoms) != n or len(velocities) != n:
        raise InputError(f"{path}: {n} atoms in the header, {len(atoms)} in Atoms")
    return LammpsData(
        title=title,
        box_lengths=box,
        type_names=names,
        masses=np.array(masses),
        types=atoms[:, 1].astype(np.int64),
        positions=positions,
        images=atoms[:, -3:].astype(np.int64),
        velocities=velocities[:, 1:4],
        molecules=molecules,
        bonds=bonds,
        bond_types=int(header.get("bond types", 0)),
        triclinic="xy xz yz" in header,
    )


def _number(word: str) -> bool:
    try:
        float(word)
    except ValueError:
        return False
    return True
