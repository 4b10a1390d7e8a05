"""Physical constants and shared material numbers (SI units).

The four fundamental constants are the exact values of the 2019 redefinition
of the SI (CODATA 2018); the vacuum permittivity is the CODATA 2018
recommended value.  Shared material numbers (the permittivity of water, room
temperature) live only here so that the solver, the fits and the tests agree.
"""

from __future__ import annotations

__all__ = [
    "EPSILON_0",
    "BOLTZMANN",
    "ELEMENTARY_CHARGE",
    "AVOGADRO",
    "WATER_RELATIVE_PERMITTIVITY",
    "ROOM_TEMPERATURE",
]

#: Vacuum permittivity [F/m] (CODATA 2018).
EPSILON_0: float = 8.8541878128e-12

#: Boltzmann constant [J/K] (exact, SI 2019).
BOLTZMANN: float = 1.380649e-23

#: Elementary charge [C] (exact, SI 2019).
ELEMENTARY_CHARGE: float = 1.602176634e-19

#: Avogadro constant [1/mol] (exact, SI 2019).
AVOGADRO: float = 6.02214076e23

#: Relative permittivity of liquid water at 25 degC [-] (static value, 78.4-78.5 in
#: the literature; 78.5 is the value used throughout Israelachvili's book).
WATER_RELATIVE_PERMITTIVITY: float = 78.5

#: Room temperature [K] (25 degC).
ROOM_TEMPERATURE: float = 298.15
