"""The model parameters: one registry of every key a granule model has, with unit, default and
valid range.

Keys are dotted, ``group.name``. The same keys are used by ``bondcal simulate --set``, by the
``[model]`` table of a study config and as factor names in designs, so any model value can be a
factor. All values are SI (m, kg/m^3, Pa, N/m^3, m/s, s); the unit is listed with each key.
Defaults are the paper's coated fertilizer (Du et al. 2021, Table 1) with the bond parameters at
the centre of the Plackett-Burman ranges (Table 2).

Each parameter also carries how people see it: the paper's symbol (``X1``..``X5``, Table 2), a
short name (``Sn``, ``σc``, ``RB``: eq. 1-3) and the display unit (mm for the bonded disk radius,
as the paper's X5), so tables, plots and exchanged files share one vocabulary. The paper's factor
symbols map to keys through :data:`PAPER_FACTORS`, derived from those symbols.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .errors import ConfigError, check_number, unknown_key
from .units import DISPLAY_UNITS, si_factor

INF = math.inf


@dataclass(frozen=True)
class Parameter:
    """One model parameter.

    Attributes
    ----------
    key : str
        Dotted key, e.g. ``"bond.radius"``.
    unit : str
        SI unit ("" for dimensionless, "-" for a choice or count).
    default : float | int | str
        Default value (SI).
    description : str
        One line for humans.
    lo, hi : float
        Valid interval; ``lo_closed``/``hi_closed`` say whether the ends are allowed.
    kind : {"float", "int", "str"}
    choices : tuple of str
        Allowed values for ``kind == "str"`` (empty: any string).
    symbol : str
        The paper's symbol (``"X5"``), "" when the paper has none.
    short : str
        Short name for tables and plots (``"RB"``); "" falls back to the symbol, then the key.
    display_unit : str
        Unit values are shown and exchanged in (``"mm"`` for ``bond.radius``); "" means
        :data:`bondcal.core.units.DISPLAY_UNITS`, else the SI unit.
    edem : str
        The field of EDEM Creator's Hertz-Mindlin with Bonding model the value goes to, typed in
        ``display_unit`` (``"Bonded Disk Radius"``: absolute, mm); "" where EDEM has none.
    """

    key: str
    unit: str
    default: Any
    description: str
    lo: float = 0.0
    hi: float = INF
    lo_closed: bool = False
    hi_closed: bool = False
    kind: str = "float"
    choices: tuple[str, ...] = ()
    symbol: str = ""
    short: str = ""
    display_unit: str = ""
    edem: str = ""

    def __post_init__(self) -> None:
        if not self.display_unit:
            object.__setattr__(self, "display_unit", DISPLAY_UNITS.get(self.key, self.unit))

    @property
    def display_scale(self) -> float:
        """Factor from the SI value to the display unit (1e3 for m -> mm)."""
        return 1.0 / si_factor(self.display_unit, self.unit, f"parameter '{self.key}'")

    @property
    def label(self) -> str:
        """``"X5 RB"``: symbol and short name where the paper has them, else the key."""
        parts = [t for t in (self.symbol, self.short) if t]
        return " ".join(parts) if parts else self.key

    def validate(self, value: Any, owner: str) -> Any:
        """Return ``value`` converted to this parameter's type, or raise :class:`ConfigError`."""
        if self.kind == "str":
            if not isinstance(value, str) or (self.choices and value not in self.choices):
                allowed = f" one of {', '.join(map(repr, self.choices))}" if self.choices else " a string"
                raise ConfigError(
                    f"The '{self.key}' parameter of {owner} must be{allowed}. Got {value!r} instead."
                )
            if "\0" in value:  # packing.file: no file name holds one (os.stat raised ValueError)
                raise ConfigError(f"The '{self.key}' parameter of {owner} holds a NUL character, which no file "
                                  f"name can. Got {value!r} instead.")
            return value
        return check_number(
            value,
            self.key,
            owner,
            lo=self.lo,
            hi=self.hi,
            lo_closed=self.lo_closed,
            hi_closed=self.hi_closed,
            unit="" if self.unit == "-" else self.unit,
            integer=self.kind == "int",
        )


def _p(key, unit, default, description, **kw) -> Parameter:
    return Parameter(key, unit, default, description, **kw)


_PARAMS = [
    # --- granule shape and packing -------------------------------------------------------------
    _p("granule.shape", "-", "sphere", "outer shape of the granule", kind="str", choices=("sphere", "ellipsoid")),
    _p("granule.diameter", "m", 3.98e-3, "equivalent diameter (shape = sphere)"),
    _p("granule.axis_x", "m", 4.08e-3, "ellipsoid length along x (shape = ellipsoid)"),
    _p("granule.axis_y", "m", 3.97e-3, "ellipsoid length along y (shape = ellipsoid)"),
    _p("granule.axis_z", "m", 3.89e-3, "ellipsoid length along z, the loading axis (shape = ellipsoid)"),
    _p("packing.sphere_radius", "m", 0.25e-3, "mean radius of the fraction spheres"),
    _p("packing.polydispersity", "", 0.1, "relative half-width of the uniform radius distribution", lo=0.0, hi=0.5, lo_closed=True, hi_closed=True),
    _p("packing.seed", "-", 1, "seed of the packing generator", kind="int", lo=0, lo_closed=True),
    _p("packing.file", "-", "", "CSV packing (x,y,z,r in m) to load instead of generating one", kind="str"),
    _p("packing.bond_radius_reference", "m", 0.0, "0: bond.radius is absolute; > 0: bond.radius is scaled by packing.sphere_radius / this (resolution studies)", lo_closed=True),
    _p("packing.break_beyond_contact_radius", "-", 0, "1: a bond also breaks when its spheres' contact spheres no longer overlap (the paper's wording of EDEM); 0: only eq. 3", kind="int", lo=0, hi=1, lo_closed=True, hi_closed=True),
    _p("packing.contact_radius_ratio", "", 1.1, "contact radius / physical radius; bonds form where contact spheres overlap", lo=1.0, hi=2.0, lo_closed=True, hi_closed=True),
    _p("packing.formation", "-", "relaxed", "state the bonds form in: 'relaxed' (stress-free FIRE packing) or 'compacted' (radii grown in the mould to packing.compacted_fraction, Hertz equilibrium, bonds formed, mould released and settled)", kind="str", choices=("relaxed", "compacted")),
    _p("packing.compacted_fraction", "", 0.6, "solid fraction the spheres are grown to in the mould (packing.formation = 'compacted')", lo=0.3, hi=0.74),
    _p("packing.settle_max_steps", "-", 60000, "most time steps of the release-and-settle phase (packing.formation = 'compacted')", kind="int", lo=1, lo_closed=True, hi=10_000_000, hi_closed=True),
    _p("packing.settle_damping", "", 0.002, "fraction of every sphere velocity removed per settle step", hi=0.5, hi_closed=True),
    _p("packing.settle_speed_tolerance", "m/s", 1e-4, "the granule counts as settled when no sphere moves faster than this"),
    _p("packing.ensemble", "-", 1, "packings per design point (seeds packing.seed, +1, ...); the responses are their mean and the spread is stored", kind="int", lo=1, lo_closed=True, hi=64, hi_closed=True),
    # --- fraction-sphere material (Table 1, fertilizer) --------------------------------------
    _p("particle.poisson_ratio", "", 0.225, "Poisson's ratio of the fertilizer", lo=-1.0, hi=0.5),
    _p("particle.density", "kg/m^3", 2474.0, "density of the fertilizer; within [1, 1e8] kg/m^3 (osmium is 2.3e4: the room above is for DEM mass scaling, more is a unit error)", lo=1.0, hi=1e8, lo_closed=True, hi_closed=True),
    _p("particle.shear_modulus", "Pa", 1.528e8, "shear modulus of the fertilizer; within [1, 1e12] Pa (diamond is 5e11 Pa)", lo=1.0, hi=1e12, lo_closed=True, hi_closed=True),
    _p("particle.restitution", "", 0.654, "fertilizer-fertilizer coefficient of restitution", hi=1.0, hi_closed=True),
    _p("particle.static_friction", "", 0.189, "fertilizer-fertilizer static friction coefficient", lo_closed=True),
    _p("particle.rolling_friction", "", 0.034, "fertilizer-fertilizer rolling friction coefficient", lo_closed=True),
    # --- platen material (Table 1, ABS) and fertilizer-ABS interaction ------------------------
    _p("platen.poisson_ratio", "", 0.394, "Poisson's ratio of the platens (ABS)", lo=-1.0, hi=0.5),
    _p("platen.density", "kg/m^3", 1060.0, "density of the platens (ABS); within [1, 1e8] kg/m^3 as particle.density", lo=1.0, hi=1e8, lo_closed=True, hi_closed=True),
    _p("platen.shear_modulus", "Pa", 8.9e8, "shear modulus of the platens (ABS); within [1, 1e12] Pa as particle.shear_modulus", lo=1.0, hi=1e12, lo_closed=True, hi_closed=True),
    _p("platen.restitution", "", 0.47, "fertilizer-ABS coefficient of restitution", hi=1.0, hi_closed=True),
    _p("platen.static_friction", "", 0.42, "fertilizer-ABS static friction coefficient", lo_closed=True),
    _p("platen.rolling_friction", "", 0.095, "fertilizer-ABS rolling friction coefficient", lo_closed=True),
    # --- parallel bond (paper eq. 1-3; X1..X5) -------------------------------------------------
    _p("bond.normal_stiffness_per_area", "N/m^3", 8.0e9, "X1: bond normal stiffness per unit area Sn", symbol="X1", short="Sn",
       edem="Normal Stiffness per unit Area"),
    _p("bond.shear_stiffness_per_area", "N/m^3", 1.6e10, "X2: bond tangential stiffness per unit area St", symbol="X2", short="St",
       edem="Shear Stiffness per unit Area"),
    _p("bond.critical_normal_stress", "Pa", 5.0e5, "X3: critical normal (tensile) stress sigma_c", symbol="X3", short="σc",
       edem="Critical Normal Stress"),
    _p("bond.critical_shear_stress", "Pa", 1.0e6, "X4: critical shear stress tau_c", symbol="X4", short="τc",
       edem="Critical Shear Stress"),
    _p("bond.radius", "m", 0.2e-3, "X5: bonded disk radius RB (absolute, as the paper's X5)", symbol="X5", short="RB",
       edem="Bonded Disk Radius"),
    _p("bond.lifecycle", "-", "formation", "'formation': bonds form once, between the pairs whose contact spheres overlap at formation; 'contact': a bond lives in its contact, as in EDEM's API example (any contact whose contact spheres overlap gets a bond, a broken bond stays broken until the contact spheres part, and parting ends the bond)", kind="str", choices=("formation", "contact")),
    _p("bond.apply_torques", "-", 1, "1: the bond's bending and twisting moments act on the spheres; 0: computed for breakage only (EDEM's internal model)", kind="int", lo=0, hi=1, lo_closed=True, hi_closed=True),
    _p("bond.rotate_stored", "-", 1, "1: the stored shear force and moments are turned with the bond each step; 0: kept in the global frame (EDEM's API example)", kind="int", lo=0, hi=1, lo_closed=True, hi_closed=True),
    _p("bond.breakage", "-", "bondcal", "'bondcal': sigma = -Fn/A + 2|Mt| RB/J (tension positive; compression alone never breaks); 'edem-legacy': sigma = |-|Fn|/A + 2|Mt| RB/J| (EDEM's API example)", kind="str", choices=("bondcal", "edem-legacy")),
    # --- model form ----------------------------------------------------------------------------
    _p("granule.force_scale", "", 1.0, "every platen force reported is this factor times the simulated one; in the quasi-static limit the same as multiplying every stiffness and strength of the model by it (the 'edem' profile's value is fitted to the paper's EDEM runs, docs/engine.md); within (0, 1000]: the edem profile's 21 is a stiffer and stronger model, a factor of 1000 or more is a unit error", hi=1e3, hi_closed=True),
    # --- the test -------------------------------------------------------------------------------
    _p("loading.platen_speed", "m/s", 0.05, "speed of the top platen (DEM is run faster than the tester's 5e-5 m/s; see docs/engine.md)"),
    _p("loading.time_step_fraction", "", 0.2, "time step as a fraction of the Rayleigh step", hi=1.0, hi_closed=True),
    _p("loading.drop_fraction", "", 0.3, "crushing = peak force before the force drops by this fraction of the peak", hi=1.0),
    _p("loading.stop_travel_after_crush", "m", 0.05e-3, "platen travel simulated past the crushing point", lo_closed=True),
    _p("loading.max_travel", "m", 1.5e-3, "maximum platen travel from first contact; past it the run is 'no-crush'"),
    # at most 1e12: the kernels read it as int64 from their float vector, and 1e21 wrapped to a
    # negative stride ("record buffer full; raise loading.record_every"); 1e12 is 1e4 runs of the step limit
    _p("loading.record_every", "-", 50, "record platen forces every K steps", kind="int", lo=1, lo_closed=True,
       hi=1e12, hi_closed=True),
    _p("loading.initial_gap", "m", 1.0e-5, "gap between the top platen and the granule at start", lo_closed=True),
]

PARAMETERS: dict[str, Parameter] = {p.key: p for p in _PARAMS}

#: The paper's factor symbols (Table 2) and their keys. Note the paper gives X5 in mm.
PAPER_FACTORS: dict[str, str] = {p.symbol: p.key for p in _PARAMS if p.symbol}

#: Response names (SI) every engine returns.
RESPONSES: dict[str, str] = {
    "crushing_displacement_m": "m",
    "crushing_load_N": "N",
}


def defaults() -> dict[str, Any]:
    """All parameters at their default values (SI)."""
    return {k: p.default for k, p in PARAMETERS.items()}


def resolve(overrides: dict[str, Any] | None = None, owner: str = "the model") -> dict[str, Any]:
    """Defaults updated with ``overrides``, every value validated.

    Parameters
    ----------
    overrides : dict
        Dotted key -> value (SI). Unknown keys raise with the nearest valid name.
    owner : str
        Where the values come from, for messages ("--set", "study.toml [model]").

    Returns
    -------
    dict
        A complete, validated parameter dictionary.
    """
    values = defaults()
    for key, value in (overrides or {}).items():
        if key not in PARAMETERS:
            raise unknown_key(key, PARAMETERS, owner)
        values[key] = PARAMETERS[key].validate(value, owner)
    return values


def parse_set_option(text: str, owner: str = "--set") -> tuple[str, Any]:
    """Parse ``KEY=VALUE`` from the command line into a validated (key, value).

    The command line is text, so a number is read from it: an int key takes ``3``, and also
    ``3.0`` or ``1e3``, as the same key in a TOML file takes ``3.0`` (a whole float); ``2.5`` is
    then refused by the key's range check, not as text.
    """
    if "=" not in text:
        raise ConfigError(f"{owner} expects KEY=VALUE, got {text!r}.")
    key, raw = (s.strip() for s in text.split("=", 1))
    if key not in PARAMETERS:
        raise unknown_key(key, PARAMETERS, owner)
    p = PARAMETERS[key]
    value: Any = raw
    if p.kind != "str":
        try:
            value = float(raw)
            if p.kind == "int":
                value = int(raw) if raw.lstrip("+-").isdigit() else value  # exact beyond 2**53
        except ValueError:
            value = raw  # validate() writes the message
    return key, p.validate(value, owner)
