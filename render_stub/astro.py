"""Time scales, Sun and Moon positions, star apparent places and horizon frames.

The geometry the renderer needs (paper §2.1-2.2, Jensen et al. 2001): where the Sun, the Moon,
the planets and the stars are in the local sky of an observer at a given instant, the Moon's
phase and orientation (librations), all as apparent topocentric directions.

Pipeline (all vectorised over times, and over stars):

1. **Time.** ISO 8601 UTC (or with an offset) → ERFA two-part Julian dates: UTC → TAI → TT
   (``erfa.dtf2d``, ``erfa.utctai``, ``erfa.taitt``; leap seconds and the pre-1972 "rubber
   second" UTC from ERFA's table), TAI → UT1 (``erfa.taiut1``) with UT1−UTC interpolated in the
   measured IERS Earth-orientation series shipped by ``astropy-iers-data`` (IERS EOP 20 C04 from
   1962, then IERS Bulletin A measured values and its one-year prediction). Outside that span
   ΔT = TT − UT1 comes from the Espenak & Meeus (2006) polynomials, joined continuously to the
   measured values (see :func:`delta_t_espenak_meeus_2006`). Before 1960-01-01 (no UTC) the
   input is read as UT (UT1). TDB − TT from ``erfa.dtdb`` (≤ 1.7 ms).
2. **Earth orientation.** IAU 2006/2000A precession-nutation (``erfa.pnm06a``, ``erfa.s06``),
   Earth rotation angle from UT1 (``erfa.era00``), polar motion from the IERS series where it
   exists (``erfa.pom00``; zero outside it); the local East-North-Up frame on the WGS84 ellipsoid
   normal at the geodetic latitude (``erfa.apco`` for the observer's barycentric position and
   velocity, via ``erfa.gd2gc``/``erfa.pvtob``). Deflection of the vertical is ignored.
3. **Bodies.** Earth: ``erfa.epv00``; Moon: ``erfa.moon98`` (Meeus 1998 ch. 47, as in the
   paper); planets: ``erfa.plan94`` (see :mod:`render_stub.planets`). Light time is iterated
   from the observer (the observer, not the geocentre: diurnal parallax of up to 1° for the Moon
   is included), then gravitational light deflection by the Sun (``erfa.ld``) and aberration by
   the observer's barycentric velocity, annual plus diurnal (``erfa.ab``). These are the
   conventions of astropy's ``get_body(...).transform_to(AltAz(pressure=0))``.
4. **Stars.** J2000 ICRS catalogue places (optional proper motion and parallax, ``erfa.pmpx``),
   light deflection by the Sun (``erfa.ldsun``), annual + diurnal aberration, the same rotation
   into the horizon frame.

Directions are returned geometric (unrefracted) unless ``refraction=True``; azimuth is always
measured from north through east (north 0°, east 90°, south 180°, west 270°).

Accuracy (measured by ``bench/astro_accuracy.py`` against astropy 8.0.3, builtin ephemeris,
IERS-B, 500 random instants 1962-2026 at latitudes −89°..+89°): stars, Moon and planets agree
to 0.002 mas from 1972 on, and to 0.26" before (astropy holds TAI−UTC at its 0h value through
each day of the drifting-UTC era, 2.6 ms of UT1 per day, and interpolates UT1−UTC across the
0.108 s step of 1972-01-01; this module interpolates UT1−TAI); the Sun to 0.5" (astropy deflects
the Sun's light by the Sun itself; no deflection is applied here). Both use the same ERFA series,
so the ephemerides set the true error: ``moon98`` 2.9" RMS / 18" worst against ELP/MPP02
(1950-2100), ``epv00`` 11 km (0.015") for the Sun (1900-2100, about twice that by 1800/2200),
``plan94`` see :mod:`render_stub.planets`. Outside the IERS span, add the ΔT uncertainty
(1 s of ΔT = 15" of sky rotation).

References
----------
- Meeus, J. 1998, *Astronomical Algorithms*, 2nd ed., Willmann-Bell: ch. 16 (refraction),
  ch. 14 (parallactic angle), ch. 47 (Moon), ch. 48 (illuminated fraction, bright limb),
  ch. 53 (librations and the position angle of the Moon's axis).
- IAU SOFA / ERFA (pyerfa 2.0): ``dtf2d``, ``utctai``, ``taitt``, ``taiut1``, ``dtdb``,
  ``epv00``, ``moon98``, ``plan94``, ``pnm06a``, ``s06``, ``era00``, ``sp00``, ``pom00``,
  ``c2tcio``, ``apco``, ``apcg``, ``ld``, ``ldsun``, ``ab``, ``pmpx``, ``ecm06``, ``nut06a``.
- Espenak, F. & Meeus, J. 2006, *Five Millennium Canon of Solar Eclipses: -1999 to +3000*,
  NASA/TP-2006-214141, §2.6 "Polynomial expressions for Delta T".
- IERS EOP 20 C04 (Bizouard et al. 2019) and IERS Bulletin A (finals2000A), as packaged by
  ``astropy-iers-data``.
- Sæmundsson, Þ. 1986, Sky & Telescope 72, 70 (refraction; Meeus eq. 16.4).
- Krisciunas, K. & Schaefer, B. E. 1991, PASP 103, 1033 (lunar magnitude against phase).
"""

from __future__ import annotations

import calendar
import datetime as _dt
import functools
import inspect
import math
import re
import warnings
from dataclasses import dataclass
from typing import Any, Mapping

import erfa
import numpy as np

__all__ = [
    "AU_KM",
    "SUPPORTED_RANGE_UTC",
    "Time",
    "parse_time",
    "delta_t_espenak_meeus_2006",
    "standard_pressure_hpa",
    "refraction_deg",
    "altaz_to_enu",
    "enu_to_altaz",
    "BodyPosition",
    "sun_position",
    "moon_position",
    "star_altaz",
    "moon_ecliptic_of_date",
    "moon_body_rotation",
    "Librations",
    "geocentric_librations",
    "MoonGeometry",
    "moon_geometry",
    "moon_magnitude_fallback",
    "ephemeris",
    "format_ephemeris_table",
]

# ---------------------------------------------------------------------------------------------
# Constants (units and sources)
# ---------------------------------------------------------------------------------------------

AU_KM = erfa.DAU / 1000.0
"""Astronomical unit in km: 149 597 870.7 km exactly (IAU 2012 Resolution B2; ERFA ``DAU``)."""

C_AU_PER_DAY = erfa.DC
"""Speed of light in au/day (ERFA ``DC`` = 86400 s / 499.004 783 836 s; IAU 2009 system)."""

DAYSEC = erfa.DAYSEC  # seconds per day (86400)
DJ00 = erfa.DJ00  # JD of J2000.0 (2451545.0)
DJM0 = erfa.DJM0  # JD − MJD offset (2400000.5)
DJC = erfa.DJC  # days per Julian century (36525)
TT_MINUS_TAI_S = 32.184  # TT − TAI in seconds, exact (IAU 1991 Resolution A4; ERFA TTMTAI)

MOON_MEAN_DISTANCE_KM = 384400.0
"""Mean Earth–Moon distance in km, the distance the lunar magnitude curve refers to
(Allen's Astrophysical Quantities, 4th ed., Cox 2000, §11.2)."""

MOON_EQUATOR_INCLINATION_DEG = 1.54242
"""I, inclination of the mean lunar equator to the ecliptic, degrees (1°32'32.7"; Meeus 1998
ch. 53, from the IAU value)."""

SUN_V_MAG_1AU = -26.74
"""Apparent V magnitude of the Sun at 1 au (Allen's Astrophysical Quantities, 4th ed.,
Cox 2000, §14.7: V = −26.74)."""

SUN_B_V = 0.653
"""B−V colour of the Sun (Ramírez et al. 2012, ApJ 752, 5: 0.653 ± 0.003)."""

MOON_B_V = 0.92
"""B−V colour of the Moon (Allen's Astrophysical Quantities, 4th ed., Cox 2000, §12.3 Table:
full Moon B−V = 0.92)."""

STAR_LUX_AT_V0 = 2.54e-6
"""Illuminance in lux of a V = 0 source outside the atmosphere (PHYSICS.md §1; 0 mag ≈ 2.54 µlx)."""

# Supported span of input times (UTC). Bounded by the ΔT model, which is only an extrapolation
# outside the measured era; ERFA's epv00/moon98 are nominally 1900-2100 and degrade slowly
# beyond (see the module docstring).
_RANGE_START = (1800, 1, 1)
_RANGE_END = (2201, 1, 1)  # exclusive
SUPPORTED_RANGE_UTC = ("1800-01-01T00:00:00Z", "2200-12-31T23:59:59.999Z")

_UTC_START = (1960, 1, 1)  # ERFA's UTC (leap-second table) begins 1960 January 1

_D2R = math.pi / 180.0
_R2D = 180.0 / math.pi
_AS2R = _D2R / 3600.0


def _quiet(func, *args):
    """Call an ERFA function with its 'dubious year' warnings silenced.

    ERFA warns (status +1) for dates outside the validity of its leap-second table (more than
    5 years after its release) and of ``epv00`` (outside 1900-2100). Both are expected here
    and documented; errors (negative statuses) still raise.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", erfa.ErfaWarning)
        return func(*args)


# ---------------------------------------------------------------------------------------------
# ΔT model (Espenak & Meeus 2006)
# ---------------------------------------------------------------------------------------------


def delta_t_espenak_meeus_2006(year):
    """ΔT = TT − UT1 in seconds from the Espenak & Meeus (2006) polynomials.

    Parameters
    ----------
    year : float or array_like
        Decimal year (e.g. 1850.5), valid here 1800-2200.

    Returns
    -------
    ndarray or float
        ΔT in seconds.

    Notes
    -----
    Espenak & Meeus 2006, NASA/TP-2006-214141 §2.6 (also "Polynomial Expressions for Delta T",
    NASA eclipse web site): piecewise polynomials fitted to the historical ΔT of Morrison &
    Stephenson (2004) and to measured values after 1955, and a parabolic extrapolation
    (−20 + 32 u², u = (y − 1820)/100 centuries) joined to the 2005-2050 polynomial after 2050.

    Uncertainty: for 1800-1900 about 1 s (telescopic timings of occultations, Morrison &
    Stephenson 2004); 1900-1955 below 0.1-0.5 s. For the future it is an extrapolation: the
    2005-2050 polynomial already exceeds the measured ΔT by 5.9 s in 2026 (measured here against
    the IERS series), and the spread of predictions grows to the order of a minute by 2100 and
    several minutes by 2200. :class:`Time` only uses this model outside the measured IERS span
    and joins it to the measured values (see :func:`parse_time`).
    """
    y = np.asarray(year, dtype=float)
    dt = np.full(y.shape, np.nan)

    def seg(mask, f):
        if np.any(mask):
            dt[mask] = f(y[mask])

    seg(y < 1860.0, lambda y: _poly(y - 1800.0, (13.72, -0.332447, 0.0068612, 0.0041116,
                                                  -0.00037436, 0.0000121272, -0.0000001699,
                                                  0.000000000875)))
    seg((y >= 1860.0) & (y < 1900.0),
        lambda y: _poly(y - 1860.0, (7.62, 0.5737, -0.251754, 0.01680668, -0.0004473624,
                                     1.0 / 233174.0)))
    seg((y >= 1900.0) & (y < 1920.0),
        lambda y: _poly(y - 1900.0, (-2.79, 1.494119, -0.0598939, 0.0061966, -0.000197)))
    seg((y >= 1920.0) & (y < 1941.0),
        lambda y: _poly(y - 1920.0, (21.20, 0.84493, -0.076100, 0.0020936)))
    seg((y >= 1941.0) & (y < 1961.0),
        lambda y: _poly(y - 1950.0, (29.07, 0.407, -1.0 / 233.0, 1.0 / 2547.0)))
    seg((y >= 1961.0) & (y < 1986.0),
        lambda y: _poly(y - 1975.0, (45.45, 1.067, -1.0 / 260.0, -1.0 / 718.0)))
    seg((y >= 1986.0) & (y < 2005.0),
        lambda y: _poly(y - 2000.0, (63.86, 0.3345, -0.060374, 0.0017275, 0.000651814,
                                     0.00002373599)))
    seg((y >= 2005.0) & (y < 2050.0),
        lambda y: _poly(y - 2000.0, (62.92, 0.32217, 0.005589)))
    seg((y >= 2050.0) & (y < 2150.0),
        lambda y: -20.0 + 32.0 * ((y - 1820.0) / 100.0) ** 2 - 0.5628 * (2150.0 - y))
    seg(y >= 2150.0, lambda y: -20.0 + 32.0 * ((y - 1820.0) / 100.0) ** 2)
    return dt if dt.ndim else float(dt)


def _poly(t, coeffs):
    out = np.zeros_like(t)
    for c in reversed(coeffs):
        out = out * t + c
    return out


# ---------------------------------------------------------------------------------------------
# IERS Earth orientation series (lazy, cached)
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _EOPTable:
    mjd: np.ndarray  # MJD (UTC) of each daily row
    ut1_tai: np.ndarray  # UT1 − TAI, s (continuous across leap seconds)
    xp_as: np.ndarray  # polar motion x, arcsec
    yp_as: np.ndarray  # polar motion y, arcsec
    source: np.ndarray  # 0 IERS C04 (final), 1 Bulletin A measured, 2 Bulletin A prediction
    delta_t_first: float  # ΔT (s) at the first row
    year_first: float
    delta_t_last: float  # ΔT (s) at the last row
    year_last: float


_EOP_SOURCE_NAMES = ("IERS EOP 20 C04", "IERS Bulletin A", "IERS Bulletin A prediction",
                     "Espenak & Meeus 2006 ΔT model")


@functools.lru_cache(maxsize=1)
def _eop_table() -> _EOPTable:
    """Load and merge the IERS series shipped by astropy-iers-data (about 30 ms, once).

    EOP 20 C04 (``eopc04.1962-now``, IERS B: daily final values from 1962-01-01) is used where
    it exists; after its last day, the rows of ``finals2000A.all`` (IERS Bulletin A: measured,
    flag 'I', then predictions, flag 'P', about one year ahead) that carry UT1−UTC.
    UT1−UTC is stored as UT1−TAI so that linear interpolation does not cross leap-second steps.
    """
    import astropy_iers_data as iers_data  # data-only package, cheap to import

    b = np.loadtxt(iers_data.IERS_B_FILE, comments="#", usecols=(4, 5, 6, 7), ndmin=2)
    mjd, xp, yp, dut1 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]
    src = np.zeros(mjd.shape, dtype=np.int8)
    last = mjd[-1]
    extra = []
    with open(iers_data.IERS_A_FILE, encoding="ascii", errors="replace") as fh:
        for line in fh:
            if len(line) < 68:
                continue
            try:
                m = float(line[7:15])
            except ValueError:
                continue
            if m <= last or not line[58:68].strip():
                continue
            pm_ok = line[18:27].strip() and line[37:46].strip()
            extra.append((m, float(line[18:27]) if pm_ok else 0.0,
                          float(line[37:46]) if pm_ok else 0.0, float(line[58:68]),
                          2 if line[57] == "P" else 1))
    if extra:
        e = np.array(extra)
        mjd = np.concatenate([mjd, e[:, 0]])
        xp = np.concatenate([xp, e[:, 1]])
        yp = np.concatenate([yp, e[:, 2]])
        dut1 = np.concatenate([dut1, e[:, 3]])
        src = np.concatenate([src, e[:, 4].astype(np.int8)])
    iy, im, iday, _ = erfa.jd2cal(DJM0, mjd)
    dat = _quiet(erfa.dat, iy, im, iday, np.zeros_like(mjd))
    ut1_tai = dut1 - dat
    dts = TT_MINUS_TAI_S - ut1_tai  # ΔT = TT − UT1 = 32.184 − (UT1 − TAI)
    return _EOPTable(mjd=mjd, ut1_tai=ut1_tai, xp_as=xp, yp_as=yp, source=src,
                     delta_t_first=float(dts[0]), year_first=_mjd_to_year(mjd[0]),
                     delta_t_last=float(dts[-1]), year_last=_mjd_to_year(mjd[-1]))


def _mjd_to_year(mjd):
    return 2000.0 + (np.asarray(mjd) + DJM0 - DJ00) / 365.25


_BLEND_YEARS = 20.0  # the offset to the IERS series at its start is faded out over 20 years


def _delta_t_outside_iers(year):
    """ΔT (s) outside the IERS span: Espenak & Meeus 2006, joined to the measured series.

    Before the first IERS day (1962-01-01) the model is offset to meet the first measured value
    and the offset fades linearly to zero over 20 years (it is 0.008 s). After the last IERS day
    (the end of the Bulletin A prediction) the model's *change* since that day is added to the
    last value, which removes the 2005-2050 polynomial's present excess (about 6 s in 2026).
    """
    tab = _eop_table()
    y = np.asarray(year, dtype=float)
    model = np.asarray(delta_t_espenak_meeus_2006(y), dtype=float)
    early = tab.delta_t_first - float(delta_t_espenak_meeus_2006(tab.year_first))
    late = tab.delta_t_last - float(delta_t_espenak_meeus_2006(tab.year_last))
    w = np.clip(1.0 - (tab.year_first - y) / _BLEND_YEARS, 0.0, 1.0)
    return np.where(y < tab.year_first, model + early * w, model + late)


# ---------------------------------------------------------------------------------------------
# Time
# ---------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Time:
    """Instants in the time scales the geometry needs (ERFA two-part Julian dates).

    Build with :func:`parse_time` (ISO strings, ``datetime``, ``numpy.datetime64``) or
    :meth:`Time.from_jd_tt`. All arrays share :attr:`shape` (``()`` for one instant).

    Attributes
    ----------
    utc1, utc2 : ndarray
        UTC as an ERFA quasi-Julian date pair (``erfa.dtf2d``). Before 1960-01-01, when UTC did
        not exist, the civil input is taken as UT (GMT) and these equal ``ut11, ut12``.
    tt1, tt2 : ndarray
        Terrestrial Time (TT) Julian date pair.
    ut11, ut12 : ndarray
        UT1 Julian date pair.
    dut1_s : ndarray
        UT1 − UTC in seconds (interpolated IERS value; from the ΔT model outside the IERS span,
        where it can exceed ±0.9 s since no future leap seconds are known).
    delta_t_s : ndarray
        ΔT = TT − UT1 in seconds.
    xp_rad, yp_rad : ndarray
        Polar motion (IERS) in radians; zero outside the IERS span.
    eop_source : ndarray of int8
        Where UT1 came from: 0 IERS EOP 20 C04, 1 IERS Bulletin A, 2 Bulletin A prediction,
        3 Espenak & Meeus 2006 ΔT model (see :attr:`eop_source_names`).
    """

    utc1: np.ndarray
    utc2: np.ndarray
    tt1: np.ndarray
    tt2: np.ndarray
    ut11: np.ndarray
    ut12: np.ndarray
    dut1_s: np.ndarray
    delta_t_s: np.ndarray
    xp_rad: np.ndarray
    yp_rad: np.ndarray
    eop_source: np.ndarray

    @property
    def shape(self) -> tuple:
        return self.tt1.shape

    @property
    def size(self) -> int:
        return int(self.tt1.size)

    @property
    def jd_tt(self) -> np.ndarray:
        """TT as a single Julian date (float64: about 40 µs resolution)."""
        return self.tt1 + self.tt2

    @property
    def jd_utc(self) -> np.ndarray:
        """UTC as a single quasi-Julian date."""
        return self.utc1 + self.utc2

    @property
    def jd_ut1(self) -> np.ndarray:
        return self.ut11 + self.ut12

    @property
    def tdb(self) -> tuple[np.ndarray, np.ndarray]:
        """TDB Julian date pair: TT + (TDB − TT) from ``erfa.dtdb`` (geocentric, ≤ 1.7 ms)."""
        dtr = erfa.dtdb(self.tt1, self.tt2, 0.0, 0.0, 0.0, 0.0)
        return self.tt1, self.tt2 + dtr / DAYSEC

    @property
    def eop_source_names(self) -> np.ndarray:
        return np.asarray(_EOP_SOURCE_NAMES)[self.eop_source]

    @property
    def iso(self):
        """UTC as ISO 8601 strings ending in ``Z`` (millisecond precision); a list for arrays."""
        out = []
        u1, u2 = np.ravel(self.utc1), np.ravel(self.utc2)
        is_utc = np.ravel(self._is_utc)
        for a, b, utc in zip(u1, u2, is_utc):
            ih = _quiet(erfa.d2dtf, "UTC" if utc else "UT1", 3, a, b)
            y, mo, d, hmsf = int(ih[0]), int(ih[1]), int(ih[2]), ih[3]
            h, mi, s, f = (int(v) for v in hmsf.tolist())
            out.append(f"{y:04d}-{mo:02d}-{d:02d}T{h:02d}:{mi:02d}:{s:02d}.{f:03d}Z")
        if self.shape == ():
            return out[0]
        return np.asarray(out).reshape(self.shape).tolist()

    @property
    def _is_utc(self) -> np.ndarray:
        return (self.utc1 + self.utc2) >= _JD_UTC_START

    def __len__(self) -> int:
        if self.shape == ():
            raise TypeError("a scalar Time has no len()")
        return self.shape[0]

    @classmethod
    def from_jd_tt(cls, jd_tt, jd_tt2=0.0) -> "Time":
        """Build a :class:`Time` from TT Julian dates (for example Meeus' examples in TD).

        Parameters
        ----------
        jd_tt, jd_tt2 : float or array_like
            TT as a Julian date, optionally split in two parts.
        """
        t1 = np.asarray(jd_tt, dtype=float)
        t2 = np.broadcast_to(np.asarray(jd_tt2, dtype=float), t1.shape)
        t1, t2 = np.broadcast_arrays(t1, t2)
        fields = []
        for a, b in zip(np.ravel(t1), np.ravel(t2)):
            if a + b >= _JD_UTC_START + 1.0:
                tai = erfa.tttai(a, b)
                utc = _quiet(erfa.taiutc, *tai)
                ih = _quiet(erfa.d2dtf, "UTC", 9, *utc)
            else:
                y = float(_mjd_to_year(a + b - DJM0))
                ut = a + b - float(_delta_t_outside_iers(y)) / DAYSEC
                ih = erfa.d2dtf("UT1", 9, ut, 0.0)
            h, mi, s, f = (int(v) for v in ih[3].tolist())
            fields.append((int(ih[0]), int(ih[1]), int(ih[2]), h, mi, s + f * 1e-9))
        arr = np.array(fields, dtype=float).reshape(t1.shape + (6,))
        return _time_from_fields(*np.moveaxis(arr, -1, 0), labels=None)


_JD_UTC_START = float(sum(erfa.cal2jd(*_UTC_START)))
_JD_RANGE_START = float(sum(erfa.cal2jd(*_RANGE_START)))
_JD_RANGE_END = float(sum(erfa.cal2jd(*_RANGE_END)))

_ISO_RE = re.compile(
    r"^\s*(?P<y>\d{4})-(?P<mo>\d{2})-(?P<d>\d{2})"
    r"(?:[Tt ](?P<h>\d{2}):(?P<mi>\d{2})(?::(?P<s>\d{2}(?:\.\d+)?))?)?"
    r"\s*(?P<tz>[Zz]|UTC|[+-]\d{2}(?::?\d{2})?)?\s*$"
)

_ISO_HELP = ("expected ISO 8601 such as '2026-12-12T21:00:00Z' or '2026-12-12T21:00:00+01:00' "
             "(no offset means UTC)")


def _fields_from_iso(text: str):
    m = _ISO_RE.match(text) if isinstance(text, str) else None
    if m is None:
        raise ValueError(f"cannot parse time {text!r}: {_ISO_HELP}")
    y, mo, d = int(m["y"]), int(m["mo"]), int(m["d"])
    h, mi = int(m["h"] or 0), int(m["mi"] or 0)
    sec = float(m["s"] or 0.0)
    if not 1 <= mo <= 12 or not 1 <= d <= calendar.monthrange(y, mo)[1]:
        raise ValueError(f"invalid date in {text!r}: month must be 01-12 and the day must exist")
    if h > 23 or mi > 59 or sec >= 61.0:
        raise ValueError(f"invalid time of day in {text!r}: hour 00-23, minute 00-59, "
                         "second 00-59 (60 only for a leap second)")
    tz = m["tz"]
    off = 0
    if tz and tz not in ("Z", "z", "UTC"):
        sign = -1 if tz[0] == "-" else 1
        digits = tz[1:].replace(":", "")
        oh, om = int(digits[:2]), int(digits[2:4] or 0)
        if oh > 14 or om > 59:
            raise ValueError(f"invalid UTC offset {tz!r} in {text!r}: expected ±hh:mm up to ±14:00")
        off = sign * (oh * 60 + om)
    if off:
        base = _dt.datetime(y, mo, d, h, mi) - _dt.timedelta(minutes=off)
        y, mo, d, h, mi = base.year, base.month, base.day, base.hour, base.minute
    return (y, mo, d, h, mi, sec)


def _fields_from_datetime(value: _dt.datetime):
    if value.tzinfo is not None:
        value = value.astimezone(_dt.timezone.utc)
    return (value.year, value.month, value.day, value.hour, value.minute,
            value.second + value.microsecond * 1e-6)


def _fields_from_datetime64(a: np.ndarray):
    a = a.astype("datetime64[us]")
    if np.any(np.isnat(a)):
        raise ValueError("cannot parse time: NaT (not-a-time) in the input")
    months = a.astype("datetime64[M]")
    days = a.astype("datetime64[D]")
    us = (a - days).astype(np.int64)
    y = a.astype("datetime64[Y]").astype(np.int64) + 1970
    mo = months.astype(np.int64) % 12 + 1
    d = (days - months.astype("datetime64[D]")).astype(np.int64) + 1
    return (y, mo, d, us // 3_600_000_000, (us // 60_000_000) % 60, (us % 60_000_000) * 1e-6)


def parse_time(time: Any) -> Time:
    """Convert input times to a :class:`Time`.

    Parameters
    ----------
    time : str, datetime.datetime, numpy.datetime64, sequence or array of these, or Time
        ISO 8601 date-times in UTC (``...Z``, or no offset) or with an offset
        (``2026-12-12T21:00:00+01:00``); leap seconds (``...T23:59:60Z``) are accepted on
        leap-second days. ``datetime`` objects: aware ones are converted, naive ones are UTC.
        ``datetime64`` values are UTC. A :class:`Time` is returned unchanged.

    Returns
    -------
    Time
        With the shape of the input (``()`` for a single value).

    Raises
    ------
    ValueError
        For an unparsable time, an invalid date, or a time outside the supported range
        1800-01-01T00:00:00Z to 2200-12-31T23:59:59Z.

    Notes
    -----
    UTC → TAI → TT with ``erfa.utctai`` and ``erfa.taitt`` (ERFA's leap-second table, including
    the drifting UTC of 1960-1972). UT1 = TAI + (UT1−TAI) (``erfa.taiut1``), with the IERS
    UT1−UTC values turned into UT1−TAI (continuous across leap seconds and the 1962-1972 UTC
    steps) and interpolated linearly, from 1962-01-01 to the end of the Bulletin A prediction
    (about a year after the data release); elsewhere UT1 = TT − ΔT with ΔT from
    :func:`delta_t_espenak_meeus_2006`, joined to the measured series. Before 1960 the input is
    taken as UT1 and TT = UT1 + ΔT.
    """
    if isinstance(time, Time):
        return time
    if isinstance(time, str):
        f = _fields_from_iso(time)
        return _time_from_fields(*(np.asarray(v, dtype=float) for v in f), labels=[time])
    if isinstance(time, _dt.datetime):
        f = _fields_from_datetime(time)
        return _time_from_fields(*(np.asarray(v, dtype=float) for v in f), labels=[str(time)])
    if isinstance(time, _dt.date):
        raise ValueError(f"cannot parse time {time!r}: give a datetime or an ISO string, "
                         "not a date")
    if isinstance(time, np.datetime64) or (isinstance(time, np.ndarray)
                                           and np.issubdtype(time.dtype, np.datetime64)):
        f = _fields_from_datetime64(np.asarray(time))
        return _time_from_fields(*(np.asarray(v, dtype=float) for v in f), labels=None)
    try:
        arr = np.asarray(time, dtype=object)
    except Exception as exc:  # pragma: no cover - exotic containers
        raise ValueError(f"cannot parse time {time!r}: {_ISO_HELP}") from exc
    if arr.ndim == 0:
        raise ValueError(f"cannot parse time {time!r}: {_ISO_HELP}")
    flat = arr.ravel()
    fields = []
    for item in flat:
        if isinstance(item, str):
            fields.append(_fields_from_iso(item))
        elif isinstance(item, _dt.datetime):
            fields.append(_fields_from_datetime(item))
        elif isinstance(item, np.datetime64):
            fields.append(tuple(float(v) for v in _fields_from_datetime64(np.asarray(item))))
        else:
            raise ValueError(f"cannot parse time {item!r}: {_ISO_HELP}")
    f = np.array(fields, dtype=float).reshape(arr.shape + (6,))
    labels = [str(v) for v in flat]
    return _time_from_fields(*np.moveaxis(f, -1, 0), labels=labels)


def _time_from_fields(y, mo, d, h, mi, sec, labels) -> Time:
    y, mo, d, h, mi, sec = np.broadcast_arrays(*(np.asarray(v, dtype=float)
                                                 for v in (y, mo, d, h, mi, sec)))
    shape = y.shape
    iy, im, iday = y.astype(np.int64), mo.astype(np.int64), d.astype(np.int64)
    ihr, imn = h.astype(np.int64), mi.astype(np.int64)
    jd0 = np.sum(erfa.cal2jd(iy, im, iday), axis=0)
    jd_plain = jd0 + (h * 3600.0 + mi * 60.0 + np.minimum(sec, 59.999999999)) / DAYSEC
    bad = (jd_plain < _JD_RANGE_START) | (jd_plain >= _JD_RANGE_END)
    if np.any(bad):
        i = int(np.flatnonzero(bad.ravel())[0])
        what = labels[i] if labels else f"{int(iy.ravel()[i]):04d}-{int(im.ravel()[i]):02d}"
        raise ValueError(f"time {what!r} is outside the supported range "
                         f"{SUPPORTED_RANGE_UTC[0]} .. {SUPPORTED_RANGE_UTC[1]}")
    is_utc = jd0 >= _JD_UTC_START

    # Leap seconds: second 60 only at 23:59 UTC of a day whose end carries a leap second.
    leap = sec >= 60.0
    if np.any(leap):
        nxt = np.sum(erfa.cal2jd(iy, im, iday), axis=0) + 1.0
        ny, nm, nd, _ = erfa.jd2cal(nxt, 0.0)
        step = (_quiet(erfa.dat, ny, nm, nd, 0.0) - _quiet(erfa.dat, iy, im, iday, 0.0))
        ok = is_utc & (ihr == 23) & (imn == 59) & (step >= 0.5)
        if np.any(leap & ~ok):
            i = int(np.flatnonzero((leap & ~ok).ravel())[0])
            what = labels[i] if labels else "input"
            raise ValueError(f"invalid second 60 in {what!r}: a leap second exists only at "
                             "23:59:60 UTC on a day that ends with one (e.g. 2016-12-31)")

    utc1 = np.empty(shape)
    utc2 = np.empty(shape)
    tt1 = np.empty(shape)
    tt2 = np.empty(shape)
    ut11 = np.empty(shape)
    ut12 = np.empty(shape)
    dut1 = np.zeros(shape)
    dts = np.empty(shape)
    xp = np.zeros(shape)
    yp = np.zeros(shape)
    src = np.full(shape, 3, dtype=np.int8)

    u = is_utc
    if np.any(u):
        a1, a2 = _quiet(erfa.dtf2d, "UTC", iy[u], im[u], iday[u], ihr[u], imn[u], sec[u])
        utc1[u], utc2[u] = a1, a2
        tai1, tai2 = _quiet(erfa.utctai, a1, a2)
        b1, b2 = erfa.taitt(tai1, tai2)
        tt1[u], tt2[u] = b1, b2
        fd = (h[u] * 3600.0 + mi[u] * 60.0 + sec[u]) / DAYSEC
        dat = _quiet(erfa.dat, iy[u], im[u], iday[u], np.minimum(fd, 1.0))
        tab = _eop_table()
        mjd = a1 - DJM0 + a2
        inside = (mjd >= tab.mjd[0]) & (mjd <= tab.mjd[-1])
        d1 = np.empty(a1.shape)
        dtt = np.empty(a1.shape)
        if np.any(inside):
            mq = mjd[inside]
            d1[inside] = np.interp(mq, tab.mjd, tab.ut1_tai) + dat[inside]
            dtt[inside] = TT_MINUS_TAI_S + dat[inside] - d1[inside]
            sidx = np.clip(np.searchsorted(tab.mjd, mq), 0, tab.mjd.size - 1)
            s_sub = src[u]
            s_sub[inside] = tab.source[sidx]
            src[u] = s_sub
            xs, ys = xp[u], yp[u]
            xs[inside] = np.interp(mq, tab.mjd, tab.xp_as) * _AS2R
            ys[inside] = np.interp(mq, tab.mjd, tab.yp_as) * _AS2R
            xp[u], yp[u] = xs, ys
        out = ~inside
        if np.any(out):
            yr = _mjd_to_year(b1[out] - DJM0 + b2[out])
            dtt[out] = _delta_t_outside_iers(yr)
            d1[out] = TT_MINUS_TAI_S + dat[out] - dtt[out]
        # NOTE: UT1 = TAI + (UT1 − TAI) with erfa.taiut1 rather than erfa.utcut1(UTC, dut1):
        # identical after 1972, but utcut1 takes TAI − UTC at 0h for the whole day, which is
        # up to 2.6 ms wrong during the drifting UTC of 1962-1971.
        c1, c2 = erfa.taiut1(tai1, tai2, d1 - dat)
        ut11[u], ut12[u] = c1, c2
        dut1[u] = d1
        dts[u] = dtt
    p = ~is_utc
    if np.any(p):
        # Before 1960 there is no UTC: the civil time is UT (GMT), taken as UT1.
        a1, a2 = erfa.dtf2d("UT1", iy[p], im[p], iday[p], ihr[p], imn[p], sec[p])
        utc1[p], utc2[p] = a1, a2
        ut11[p], ut12[p] = a1, a2
        dtt = _delta_t_outside_iers(_mjd_to_year(a1 - DJM0 + a2))
        b1, b2 = erfa.ut1tt(a1, a2, dtt)
        tt1[p], tt2[p] = b1, b2
        dts[p] = dtt
    return Time(utc1=utc1, utc2=utc2, tt1=tt1, tt2=tt2, ut11=ut11, ut12=ut12, dut1_s=dut1,
                delta_t_s=dts, xp_rad=xp, yp_rad=yp, eop_source=src)


# ---------------------------------------------------------------------------------------------
# Observer, frames
# ---------------------------------------------------------------------------------------------


def _check_observer(lat_deg, lon_deg, elevation_m):
    lat = np.asarray(lat_deg, dtype=float)
    lon = np.asarray(lon_deg, dtype=float)
    h = np.asarray(elevation_m, dtype=float)
    if not np.all(np.isfinite(lat)) or np.any(np.abs(lat) > 90.0):
        raise ValueError(f"latitude {lat_deg!r} out of range: geodetic latitude must be in "
                         "[-90, 90] degrees (north positive)")
    if not np.all(np.isfinite(lon)) or np.any(lon < -180.0) or np.any(lon > 360.0):
        raise ValueError(f"longitude {lon_deg!r} out of range: must be in [-180, 360] degrees "
                         "(east positive)")
    if not np.all(np.isfinite(h)) or np.any(h < -1000.0) or np.any(h > 20000.0):
        raise ValueError(f"elevation {elevation_m!r} out of range: must be in [-1000, 20000] m "
                         "above the WGS84 ellipsoid")
    return lat, lon, h


@dataclass(frozen=True, eq=False)
class _Frame:
    """Per time and observer: ERFA astrometry context and rotation matrices."""

    time: Time
    tdb1: np.ndarray
    tdb2: np.ndarray
    astrom: np.ndarray  # eraASTROM (topocentric from apco, or geocentric from apcg)
    bpn: np.ndarray  # (...,3,3) GCRS → CIRS
    cirs_to_enu: np.ndarray  # (...,3,3)
    gcrs_to_enu: np.ndarray  # (...,3,3)
    eo: np.ndarray  # equation of the origins (rad): α_equinox = α_CIO − eo
    lat_rad: np.ndarray
    geocentric: bool


def _enu_basis(lat_rad, lon_rad):
    """Rows: east, north, up unit vectors in ITRS for a geodetic latitude and longitude."""
    sl, cl = np.sin(lat_rad), np.cos(lat_rad)
    so, co = np.sin(lon_rad), np.cos(lon_rad)
    z = np.zeros_like(sl * so)
    e = np.stack([-so + z, co + z, z], axis=-1)
    n = np.stack([-sl * co, -sl * so, cl + z], axis=-1)
    u = np.stack([cl * co, cl * so, sl + z], axis=-1)
    return np.stack([e, n, u], axis=-2)


def _frame(time, lat_deg, lon_deg, elevation_m, geocentric=False) -> _Frame:
    t = parse_time(time)
    lat, lon, h = _check_observer(lat_deg, lon_deg, elevation_m)
    tdb1, tdb2 = t.tdb
    ehpv, ebpv = _quiet(erfa.epv00, tdb1, tdb2)
    rnpb = erfa.pnm06a(t.tt1, t.tt2)
    x, y = erfa.bpn2xy(rnpb)
    s = erfa.s06(t.tt1, t.tt2, x, y)
    era = erfa.era00(t.ut11, t.ut12)
    sp = erfa.sp00(t.tt1, t.tt2)
    elong, phi = lon * _D2R, lat * _D2R
    if geocentric:
        astrom = erfa.apcg(tdb1, tdb2, ebpv, ehpv["p"])
        bpn = erfa.c2ixys(x, y, s)
    else:
        astrom = erfa.apco(tdb1, tdb2, ebpv, ehpv["p"], x, y, s, era, elong, phi, h,
                           t.xp_rad, t.yp_rad, sp, 0.0, 0.0)
        bpn = astrom["bpn"]
    rpom = erfa.pom00(t.xp_rad, t.yp_rad, sp)
    cirs_to_itrs = erfa.rxr(rpom, erfa.rz(era, np.broadcast_to(np.eye(3), era.shape + (3, 3))))
    enu = _enu_basis(phi, elong)
    cirs_to_enu = enu @ cirs_to_itrs
    gcrs_to_enu = cirs_to_enu @ bpn
    eo = erfa.eors(rnpb, s)
    shape = np.broadcast_shapes(t.shape, np.shape(lat), np.shape(lon), np.shape(h))
    astrom = np.broadcast_to(astrom, shape)
    return _Frame(time=t, tdb1=tdb1, tdb2=tdb2, astrom=astrom, bpn=bpn, cirs_to_enu=cirs_to_enu,
                  gcrs_to_enu=gcrs_to_enu, eo=eo, lat_rad=np.broadcast_to(phi, shape),
                  geocentric=geocentric)


def _apply(m, v):
    """Rotate vectors: m (...,3,3) applied to v (...,3)."""
    return np.einsum("...ij,...j->...i", m, v)


def _unit(v):
    return v / np.linalg.norm(v, axis=-1, keepdims=True)


def enu_to_altaz(enu):
    """Altitude and azimuth (degrees) of East-North-Up direction vectors.

    Parameters
    ----------
    enu : array_like, shape (..., 3)
        x = east, y = north, z = up (need not be normalised).

    Returns
    -------
    alt_deg, az_deg : ndarray
        Altitude above the horizon and azimuth measured from north through east, in [0, 360).
    """
    v = np.asarray(enu, dtype=float)
    alt = np.arctan2(v[..., 2], np.hypot(v[..., 0], v[..., 1])) * _R2D
    az = np.mod(np.arctan2(v[..., 0], v[..., 1]) * _R2D, 360.0)
    return alt, az


def altaz_to_enu(alt_deg, az_deg):
    """Unit direction vectors in the local East-North-Up frame.

    Parameters
    ----------
    alt_deg, az_deg : array_like
        Altitude and azimuth (from north through east), degrees; broadcast together.

    Returns
    -------
    ndarray, shape (..., 3), float64
        x = east, y = north, z = up: (cos alt sin az, cos alt cos az, sin alt).
    """
    a = np.asarray(alt_deg, dtype=float) * _D2R
    z = np.asarray(az_deg, dtype=float) * _D2R
    a, z = np.broadcast_arrays(a, z)
    ca = np.cos(a)
    return np.stack([ca * np.sin(z), ca * np.cos(z), np.sin(a)], axis=-1)


# ---------------------------------------------------------------------------------------------
# Refraction
# ---------------------------------------------------------------------------------------------


def standard_pressure_hpa(elevation_m):
    """Pressure of the ICAO/ISO standard atmosphere at a height (hPa).

    P = 1013.25 hPa · (1 − 0.0065 h / 288.15 K)^5.25588 (ISO 2533:1975, troposphere; lapse rate
    6.5 K/km, sea-level 288.15 K, exponent g·M/(R·L)).
    """
    h = np.asarray(elevation_m, dtype=float)
    return 1013.25 * np.power(np.clip(1.0 - 0.0065 * h / 288.15, 1e-6, None), 5.25588)


_REFRACTION_MIN_ALT_DEG = -1.0  # the formula is used down to this true altitude
_REFRACTION_ZERO_ALT_DEG = -5.0  # and faded linearly to zero refraction here


def refraction_deg(alt_deg, pressure_hpa=1010.0, temperature_c=10.0):
    """Atmospheric refraction R = apparent − true altitude (degrees), Sæmundsson (1986).

    Parameters
    ----------
    alt_deg : array_like
        True (geometric) altitude in degrees.
    pressure_hpa : float or array_like
        Air pressure at the observer in hPa (default 1010, the formula's reference).
        :func:`standard_pressure_hpa` gives a default for an elevation.
    temperature_c : float or array_like
        Air temperature in °C (default 10, the formula's reference).

    Returns
    -------
    ndarray or float
        Refraction in degrees (≥ 0; 0 where pressure is 0).

    Notes
    -----
    Meeus 1998 eq. 16.4: R[arcmin] = 1.02 / tan(h + 10.3/(h + 5.11)) with h in degrees, plus
    0.0019279' so that R = 0 at the zenith, scaled by (P/1010 hPa)·(283 K/(273 K + T)). About
    0.1' (6") agreement with the standard tables above 15° altitude and ~1' near the horizon
    (29' at h = 0). Below h = −1° (objects that cannot be seen) the refraction fades linearly
    from its value at −1° (39') to 0 at −5°, so the apparent altitude stays monotonic and deep
    objects keep their geometric altitude.
    """
    alt = np.asarray(alt_deg, dtype=float)
    h = np.maximum(alt, _REFRACTION_MIN_ALT_DEG)
    p = np.asarray(pressure_hpa, dtype=float)
    tc = np.asarray(temperature_c, dtype=float)
    if np.any(p < 0) or np.any(tc <= -273.15):
        raise ValueError("pressure must be >= 0 hPa and temperature above -273.15 °C")
    r_arcmin = 1.02 / np.tan((h + 10.3 / (h + 5.11)) * _D2R) + 0.0019279
    # NOTE: below -1° the formula is meaningless (no line of sight through the atmosphere);
    # fade linearly to 0 at -5° so that deep objects keep their geometric altitude.
    fade = np.clip((alt - _REFRACTION_ZERO_ALT_DEG)
                   / (_REFRACTION_MIN_ALT_DEG - _REFRACTION_ZERO_ALT_DEG), 0.0, 1.0)
    r = (np.maximum(r_arcmin, 0.0) * fade / 60.0 * (p / 1010.0) * (283.0 / (273.0 + tc)))
    return r if np.ndim(r) else float(r)


def _refract(alt, refraction, elevation_m, pressure_hpa, temperature_c):
    if not refraction:
        return alt
    p = standard_pressure_hpa(elevation_m) if pressure_hpa is None else pressure_hpa
    return alt + refraction_deg(alt, p, temperature_c)


# ---------------------------------------------------------------------------------------------
# Solar-system bodies
# ---------------------------------------------------------------------------------------------

_PLAN94_INDEX = {"mercury": 1, "venus": 2, "mars": 4, "jupiter": 5, "saturn": 6,
                 "uranus": 7, "neptune": 8}


def _body_bary(body: str, tdb1, tdb2):
    """Barycentric (BCRS, ICRS axes) position of a body and of the Sun, au."""
    pvh, pvb = _quiet(erfa.epv00, tdb1, tdb2)
    earth = pvb["p"]
    sun = earth - pvh["p"]
    if body == "sun":
        return sun, sun
    if body == "moon":
        # moon98 takes TT; TDB − TT (≤ 1.7 ms) is far below its accuracy (ERFA note 4).
        return earth + erfa.moon98(tdb1, tdb2)["p"], sun
    idx = _PLAN94_INDEX[body]
    return sun + _quiet(erfa.plan94, tdb1, tdb2, idx)["p"], sun


def _observe(body: str, fr: _Frame):
    """Light-time-corrected geometric and apparent direction of a body from the observer.

    Returns p (observer → body at emission, au), body and Sun barycentric positions at emission,
    the emission delay (days), and the apparent (proper) GCRS unit vector.
    """
    eb = fr.astrom["eb"]
    tau = np.zeros(fr.astrom.shape)
    for _ in range(3):  # 3 iterations: residual below 1e-9 s for the Sun, far less for the Moon
        pb, sunb = _body_bary(body, fr.tdb1, fr.tdb2 - tau)
        p = pb - eb
        tau = np.linalg.norm(p, axis=-1) / C_AU_PER_DAY
    u = _unit(p)
    if body == "sun":
        pnat = u
    else:
        # Light deflection by the Sun for a source at finite distance (ERFA ld: q = Sun → body).
        q = _unit(pb - sunb)
        pnat = erfa.ld(1.0, u, q, fr.astrom["eh"], fr.astrom["em"], 1e-6)
    ppr = erfa.ab(pnat, fr.astrom["v"], fr.astrom["em"], fr.astrom["bm1"])
    return p, pb, sunb, tau, ppr


@dataclass(frozen=True, eq=False)
class BodyPosition:
    """Apparent topocentric place of a solar-system body.

    Attributes
    ----------
    altitude_deg : float or ndarray
        Altitude above the horizon (refracted only if requested).
    azimuth_deg : float or ndarray
        Azimuth in degrees from north through east, [0, 360).
    distance_km : float or ndarray
        Observer–body distance (light-time corrected), km.
    enu : ndarray, shape (..., 3)
        Unit vector toward the body, East-North-Up, geometric (unrefracted) apparent direction.
    ra_deg, dec_deg : float or ndarray
        Apparent topocentric right ascension and declination, true equator and equinox of date.
    """

    altitude_deg: Any
    azimuth_deg: Any
    distance_km: Any
    enu: np.ndarray
    ra_deg: Any
    dec_deg: Any


def _out(x):
    x = np.asarray(x)
    return float(x) if x.ndim == 0 else x


def _position(body, time, lat_deg, lon_deg, elevation_m, refraction, pressure_hpa,
              temperature_c) -> BodyPosition:
    fr = _frame(time, lat_deg, lon_deg, elevation_m)
    p, _, _, _, ppr = _observe(body, fr)
    return _position_from(fr, p, ppr, refraction, elevation_m, pressure_hpa, temperature_c)


def _position_from(fr, p, ppr, refraction, elevation_m, pressure_hpa, temperature_c):
    enu = _apply(fr.gcrs_to_enu, ppr)
    alt, az = enu_to_altaz(enu)
    alt = _refract(alt, refraction, elevation_m, pressure_hpa, temperature_c)
    cirs = _apply(fr.bpn, ppr)
    ra, dec = erfa.c2s(cirs)
    ra = np.mod((ra - fr.eo) * _R2D, 360.0)
    return BodyPosition(altitude_deg=_out(alt), azimuth_deg=_out(az),
                        distance_km=_out(np.linalg.norm(p, axis=-1) * AU_KM), enu=enu,
                        ra_deg=_out(ra), dec_deg=_out(dec * _R2D))


def sun_position(time, lat_deg, lon_deg, elevation_m=0.0, refraction=False, *,
                 pressure_hpa=None, temperature_c=10.0) -> BodyPosition:
    """Apparent topocentric position of the Sun.

    Parameters
    ----------
    time : str, datetime, datetime64, sequence or Time
        UTC instant(s), see :func:`parse_time`.
    lat_deg, lon_deg : float or array_like
        Geodetic latitude (north +) and longitude (east +) on WGS84, degrees.
    elevation_m : float or array_like
        Height above the WGS84 ellipsoid, m.
    refraction : bool
        Add :func:`refraction_deg` to the altitude (``enu`` stays geometric).
    pressure_hpa, temperature_c : float, optional
        For refraction; pressure defaults to :func:`standard_pressure_hpa` at the elevation.

    Returns
    -------
    BodyPosition

    Notes
    -----
    Sun = Earth barycentric − heliocentric position from ``erfa.epv00`` at the emission time
    (light time iterated from the observer), aberration from the observer's barycentric
    velocity, IAU 2006/2000A precession-nutation, UT1-based Earth rotation, IERS polar motion.
    Measured agreement with astropy 8.0 (builtin ephemeris, AltAz pressure=0): see
    ``bench/astro_accuracy.py``.
    """
    return _position("sun", time, lat_deg, lon_deg, elevation_m, refraction, pressure_hpa,
                     temperature_c)


def moon_position(time, lat_deg, lon_deg, elevation_m=0.0, refraction=False, *,
                  pressure_hpa=None, temperature_c=10.0) -> BodyPosition:
    """Apparent topocentric position of the Moon (Meeus 1998 ch. 47 via ``erfa.moon98``).

    Diurnal parallax (up to 1°, paper §2.1) is included: the light-time-corrected vector is
    taken from the observer's position. Parameters and return as :func:`sun_position`.
    ``moon98`` is within 2.9" RMS, 18" worst, of ELP/MPP02 over 1950-2100 (ERFA note 3).
    """
    return _position("moon", time, lat_deg, lon_deg, elevation_m, refraction, pressure_hpa,
                     temperature_c)


# ---------------------------------------------------------------------------------------------
# Stars
# ---------------------------------------------------------------------------------------------


def star_altaz(ra_deg, dec_deg, time, lat_deg, lon_deg, elevation_m=0.0, refraction=False, *,
               pm_ra_cosdec_mas_yr=None, pm_dec_mas_yr=None, parallax_mas=None,
               pressure_hpa=None, temperature_c=10.0, return_enu=False):
    """Apparent topocentric altitude and azimuth of catalogue stars.

    Parameters
    ----------
    ra_deg, dec_deg : array_like, shape S
        ICRS (J2000) right ascension and declination at epoch J2000.0, degrees.
    time : str, datetime, datetime64, sequence or Time
        UTC instant(s), shape T (see :func:`parse_time`).
    lat_deg, lon_deg, elevation_m : float
        Observer (geodetic WGS84, east longitude positive, metres above the ellipsoid).
    refraction : bool
        Add :func:`refraction_deg` to the altitudes.
    pm_ra_cosdec_mas_yr, pm_dec_mas_yr : array_like, optional
        Proper motion μα·cos δ and μδ in mas/yr (epoch J2000.0); ignored when not given.
    parallax_mas : array_like, optional
        Annual parallax in mas (applied with the proper motion through ``erfa.pmpx``).
    pressure_hpa, temperature_c : float, optional
        For refraction (defaults: standard atmosphere at the elevation, 10 °C).
    return_enu : bool
        Also return the geometric East-North-Up unit vectors, shape T + S + (3,).

    Returns
    -------
    alt_deg, az_deg : ndarray, shape T + S
        Altitude and azimuth (north through east, degrees). With ``return_enu``, a third array.

    Notes
    -----
    Catalogue direction (optionally moved by ``erfa.pmpx``) → light deflection by the Sun
    (``erfa.ldsun``) → aberration with the observer's barycentric velocity (annual and diurnal,
    up to 20.5" + 0.3"; ``erfa.ab``) → GCRS-to-ENU rotation (IAU 2006/2000A, ERA from UT1, polar
    motion). The paper omitted aberration; it is included. About 5 ms for 40,000 stars at one
    time (measured in ``bench/astro_accuracy.py``).
    """
    fr = _frame(time, lat_deg, lon_deg, elevation_m)
    if np.ndim(fr.astrom) and fr.astrom.shape != fr.time.shape:
        raise ValueError("star_altaz takes one observer (scalar latitude/longitude/elevation)")
    ra = np.asarray(ra_deg, dtype=float) * _D2R
    dec = np.asarray(dec_deg, dtype=float) * _D2R
    ra, dec = np.broadcast_arrays(ra, dec)
    if np.any(np.abs(dec) > math.pi / 2 + 1e-12) or not np.all(np.isfinite(ra + dec)):
        raise ValueError("star declinations must be finite and within [-90, 90] degrees")
    tshape = fr.time.shape
    sshape = ra.shape
    astrom = fr.astrom.reshape(tshape + (1,) * len(sshape))
    if pm_ra_cosdec_mas_yr is None and pm_dec_mas_yr is None and parallax_mas is None:
        pco = erfa.s2c(ra, dec)
        pco = np.broadcast_to(pco, tshape + sshape + (3,))
    else:
        pmr = np.zeros(sshape) if pm_ra_cosdec_mas_yr is None else np.asarray(
            pm_ra_cosdec_mas_yr, dtype=float)
        pmd = np.zeros(sshape) if pm_dec_mas_yr is None else np.asarray(pm_dec_mas_yr,
                                                                        dtype=float)
        px = np.zeros(sshape) if parallax_mas is None else np.asarray(parallax_mas, dtype=float)
        mas = _AS2R / 1000.0
        cosd = np.cos(dec)
        # ERFA wants dα/dt, not μα·cos δ (undefined exactly at a pole: taken as 0 there)
        pr = np.where(cosd > 1e-12, pmr * mas / np.where(cosd > 1e-12, cosd, 1.0), 0.0)
        pco = erfa.pmpx(ra, dec, pr, pmd * mas, px / 1000.0, 0.0, astrom["pmt"], astrom["eb"])
    pnat = erfa.ldsun(pco, astrom["eh"], astrom["em"])
    ppr = erfa.ab(pnat, astrom["v"], astrom["em"], astrom["bm1"])
    m = fr.gcrs_to_enu
    if tshape:
        enu = np.matmul(ppr.reshape(tshape + (-1, 3)), np.swapaxes(m, -1, -2))
        enu = enu.reshape(tshape + sshape + (3,))
    else:
        enu = ppr @ m.T
    alt, az = enu_to_altaz(enu)
    alt = _refract(alt, refraction, elevation_m, pressure_hpa, temperature_c)
    if return_enu:
        return alt, az, enu
    return alt, az


# ---------------------------------------------------------------------------------------------
# Moon: ecliptic place, orientation (librations), geometry
# ---------------------------------------------------------------------------------------------


def _moon_arguments(T):
    """Meeus 1998 eqs. 47.2-47.6 and 47.6: D, M, M', F, Ω (degrees) and E, T in TT centuries."""
    D = _poly(T, (297.8501921, 445267.1114034, -0.0018819, 1.0 / 545868.0, -1.0 / 113065000.0))
    M = _poly(T, (357.5291092, 35999.0502909, -0.0001536, 1.0 / 24490000.0))
    Mp = _poly(T, (134.9633964, 477198.8675055, 0.0087414, 1.0 / 69699.0, -1.0 / 14712000.0))
    F = _poly(T, (93.2720950, 483202.0175233, -0.0036539, -1.0 / 3526000.0, 1.0 / 863310000.0))
    Om = _poly(T, (125.0445479, -1934.1362891, 0.0020754, 1.0 / 467441.0, -1.0 / 60616000.0))
    E = _poly(T, (1.0, -0.002516, -0.0000074))
    return D, M, Mp, F, Om, E


def _physical_librations(T):
    """ρ, σ, τ (degrees): the Moon's physical librations, Meeus 1998 ch. 53 (after Eckhardt).

    ρ is the libration in inclination, σ the node libration times sin I (a displacement of the
    pole at right angles), τ the libration in longitude.
    """
    D, M, Mp, F, Om, E = (np.asarray(v) for v in _moon_arguments(T))
    K1 = (119.75 + 131.849 * T) * _D2R
    K2 = (72.56 + 20.186 * T) * _D2R
    D, M, Mp, F, Om = (v * _D2R for v in (D, M, Mp, F, Om))
    s, c = np.sin, np.cos
    rho = (-0.02752 * c(Mp) - 0.02245 * s(F) + 0.00684 * c(Mp - 2 * F) - 0.00293 * c(2 * F)
           - 0.00085 * c(2 * F - 2 * D) - 0.00054 * c(Mp - 2 * D) - 0.00020 * s(Mp + F)
           - 0.00020 * c(Mp + 2 * F) - 0.00020 * c(Mp - F) + 0.00014 * c(Mp + 2 * F - 2 * D))
    sigma = (-0.02816 * s(Mp) + 0.02244 * c(F) - 0.00682 * s(Mp - 2 * F) - 0.00279 * s(2 * F)
             - 0.00083 * s(2 * F - 2 * D) + 0.00069 * s(Mp - 2 * D) + 0.00040 * c(Mp + F)
             - 0.00025 * s(2 * Mp) - 0.00023 * s(Mp + 2 * F) + 0.00020 * c(Mp - F)
             + 0.00019 * s(Mp - F) + 0.00013 * s(Mp + 2 * F - 2 * D) - 0.00010 * c(Mp - 3 * F))
    tau = (0.02520 * E * s(M) + 0.00473 * s(2 * Mp - 2 * F) - 0.00467 * s(Mp)
           + 0.00396 * s(K1) + 0.00276 * s(2 * Mp - 2 * D) + 0.00196 * s(Om)
           - 0.00183 * c(Mp - F) + 0.00115 * s(Mp - 2 * D) - 0.00096 * s(Mp - D)
           + 0.00046 * s(2 * F - 2 * D) - 0.00039 * s(Mp - F) - 0.00032 * s(Mp - M - D)
           + 0.00027 * s(2 * Mp - M - 2 * D) + 0.00023 * s(K2) - 0.00014 * s(2 * D)
           + 0.00014 * c(2 * Mp - 2 * F) - 0.00012 * s(Mp - 2 * F) - 0.00012 * s(2 * Mp)
           + 0.00011 * s(2 * Mp - 2 * M - 2 * D))
    return rho, sigma, tau


def _moon_rotation_tt(tt1, tt2):
    tt1, tt2 = np.broadcast_arrays(np.asarray(tt1, dtype=float), np.asarray(tt2, dtype=float))
    T = ((tt1 - DJ00) + tt2) / DJC
    _, _, _, F, Om, _ = _moon_arguments(T)
    rho, sigma, tau = _physical_librations(T)
    inc = MOON_EQUATOR_INCLINATION_DEG
    dnode = sigma / math.sin(inc * _D2R)
    r = erfa.ecm06(tt1, tt2)  # GCRS → mean ecliptic and equinox of date (IAU 2006)
    r = erfa.rz((Om + dnode) * _D2R, r)
    r = erfa.rx(-(inc + rho) * _D2R, r)
    r = erfa.rz((F + 180.0 + tau - dnode) * _D2R, r)
    return r


def moon_body_rotation(time) -> np.ndarray:
    """Rotation matrix from GCRS (ICRS axes) to the Moon's body-fixed selenographic frame.

    Parameters
    ----------
    time : str, datetime, datetime64, sequence or Time
        Instant(s) at which the Moon's orientation applies (use the light-emission time for
        what an observer sees; :func:`moon_geometry` does).

    Returns
    -------
    ndarray, shape (..., 3, 3)
        ``R @ v_gcrs`` gives body coordinates: z toward the lunar north pole, x toward
        selenographic longitude 0 (the mean sub-Earth point), y toward longitude +90° (east, the
        Mare Crisium side).

    Notes
    -----
    Meeus 1998 ch. 53 (Cassini's laws with Eckhardt's physical librations): the lunar equator is
    inclined I + ρ to the mean ecliptic of date, its ascending node is at Ω + σ/sin I and the
    prime meridian lies F + 180° + τ − σ/sin I beyond the node along the equator; F, Ω are the
    Moon's argument of latitude and mean node (Meeus 47.5, 47.7). Rotating the geocentric
    direction reproduces Meeus' linearised libration formulas (53.1-53.2 with l'', b'') to
    0.001°; the IAU/WGCCRE 2009 rotation model of the Moon agrees within about 0.01-0.02°.
    """
    t = parse_time(time)
    return _moon_rotation_tt(t.tt1, t.tt2)


def _geocentric_moon_tt(tt1, tt2):
    """Light-time-corrected geocentric Moon vector (GCRS, au) and the light time (days)."""
    tau = np.zeros(np.shape(tt1))
    for _ in range(2):
        p = erfa.moon98(tt1, tt2 - tau)["p"]
        tau = np.linalg.norm(p, axis=-1) / C_AU_PER_DAY
    return p, tau


def moon_ecliptic_of_date(time):
    """Geocentric ecliptic place of the Moon, referred to the mean ecliptic and equinox of date.

    Parameters
    ----------
    time : str, datetime, datetime64, sequence or Time

    Returns
    -------
    lon_deg, lat_deg, distance_km, apparent_lon_deg
        Longitude λ and latitude β (light-time corrected, as Meeus ch. 47 gives them), the
        centre-to-centre distance Δ in km (at the emission time), and λ + Δψ (nutation in
        longitude from IAU 2000A, ``erfa.nut06a``).

    Notes
    -----
    ``erfa.moon98`` is Meeus' series without the constant −0.70" light-time term in L'; here
    the light time is applied by evaluating it at t − Δ/c, so λ matches Meeus Example 47.a.
    """
    t = parse_time(time)
    p, _ = _geocentric_moon_tt(t.tt1, t.tt2)
    e = _apply(erfa.ecm06(t.tt1, t.tt2), p)
    lon, lat = erfa.c2s(e)
    dpsi, _ = erfa.nut06a(t.tt1, t.tt2)
    lon_deg = np.mod(lon * _R2D, 360.0)
    return (_out(lon_deg), _out(lat * _R2D), _out(np.linalg.norm(p, axis=-1) * AU_KM),
            _out(np.mod(lon_deg + dpsi * _R2D, 360.0)))


@dataclass(frozen=True, eq=False)
class Librations:
    """Geocentric librations of the Moon by Meeus' formulas (degrees).

    Attributes
    ----------
    l_optical_deg, b_optical_deg : optical librations l', b' (Meeus 53.1).
    l_deg, b_deg : total librations l = l' + l'', b = b' + b'' (selenographic longitude and
        latitude of the sub-Earth point).
    axis_pa_deg : position angle P of the Moon's axis (Meeus 53.3), from celestial north of date
        through east.
    sub_solar_lon_deg, sub_solar_lat_deg : selenographic l0, b0 of the Sun.
    """

    l_optical_deg: Any
    b_optical_deg: Any
    l_deg: Any
    b_deg: Any
    axis_pa_deg: Any
    sub_solar_lon_deg: Any
    sub_solar_lat_deg: Any


def _meeus_libration_angles(T, lam_mean_deg, beta_deg):
    """Meeus 1998 eqs. 53.1 (optical) and physical librations for a direction (λ, β)."""
    _, _, _, F, Om, _ = _moon_arguments(T)
    rho, sigma, tau = _physical_librations(T)
    inc = MOON_EQUATOR_INCLINATION_DEG * _D2R
    W = (lam_mean_deg - Om) * _D2R
    b = beta_deg * _D2R
    A = np.arctan2(np.sin(W) * np.cos(b) * np.cos(inc) - np.sin(b) * np.sin(inc),
                   np.cos(W) * np.cos(b))
    lp = np.mod(A * _R2D - F + 180.0, 360.0) - 180.0
    bp = np.arcsin(-np.sin(W) * np.cos(b) * np.sin(inc) - np.sin(b) * np.cos(inc)) * _R2D
    lpp = -tau + (rho * np.cos(A) + sigma * np.sin(A)) * np.tan(bp * _D2R)
    bpp = sigma * np.cos(A) - rho * np.sin(A)
    return lp, bp, lpp, bpp, rho, sigma, Om


def geocentric_librations(time) -> Librations:
    """Librations and axis position angle of the Moon seen from the Earth's centre (Meeus ch. 53).

    The formulas of Meeus 1998 ch. 53, literally (optical librations 53.1, physical librations
    after Eckhardt, P from 53.3, the Sun's selenographic position from λH, βH), fed with the
    light-time-corrected ``moon98`` place and the Sun from ``erfa.epv00`` (aberration
    −20.4898"/R as Meeus 25.10). :func:`moon_geometry` gives the topocentric values (diurnal
    libration included) by rotating vectors with :func:`moon_body_rotation`.

    Returns
    -------
    Librations
    """
    t = parse_time(time)
    T = ((t.tt1 - DJ00) + t.tt2) / DJC
    p, _ = _geocentric_moon_tt(t.tt1, t.tt2)
    ecm = erfa.ecm06(t.tt1, t.tt2)
    lon, lat = erfa.c2s(_apply(ecm, p))
    lam, beta = lon * _R2D, lat * _R2D
    delta_au = np.linalg.norm(p, axis=-1)
    dpsi, deps = erfa.nut06a(t.tt1, t.tt2)
    eps = erfa.obl06(t.tt1, t.tt2) + deps
    lp, bp, lpp, bpp, rho, sigma, Om = _meeus_libration_angles(T, lam, beta)
    l_tot, b_tot = lp + lpp, bp + bpp
    # Position angle of the axis (Meeus 53.3)
    inc = MOON_EQUATOR_INCLINATION_DEG
    V = (Om + dpsi * _R2D + sigma / math.sin(inc * _D2R)) * _D2R
    sir, cir = np.sin((inc + rho) * _D2R), np.cos((inc + rho) * _D2R)
    X = sir * np.sin(V)
    Y = sir * np.cos(V) * np.cos(eps) - cir * np.sin(eps)
    omega = np.arctan2(X, Y)
    lam_app = lam * _D2R + dpsi
    b_r = beta * _D2R
    alpha = np.arctan2(np.sin(lam_app) * np.cos(eps) - np.tan(b_r) * np.sin(eps),
                       np.cos(lam_app))
    P = np.arcsin(np.clip(np.hypot(X, Y) * np.cos(alpha - omega) / np.cos(b_tot * _D2R), -1, 1))
    # The Sun: geocentric, light-time corrected, then aberration and nutation (Meeus ch. 25).
    tdb1, tdb2 = t.tdb
    pvh, pvb = _quiet(erfa.epv00, tdb1, tdb2)
    tau = np.zeros(t.shape)
    for _ in range(2):
        sb, _ = _body_bary("sun", tdb1, tdb2 - tau)
        ps = sb - pvb["p"]
        tau = np.linalg.norm(ps, axis=-1) / C_AU_PER_DAY
    slon, slat = erfa.c2s(_apply(ecm, ps))
    R = np.linalg.norm(ps, axis=-1)
    lam0 = slon * _R2D + dpsi * _R2D - 20.4898 / 3600.0 / R
    lam_app_deg = lam + dpsi * _R2D
    ratio = delta_au / R
    lamH = lam0 + 180.0 + ratio * _R2D * np.cos(b_r) * np.sin((lam0 - lam_app_deg) * _D2R)
    betaH = ratio * beta
    l0p, b0p, l0pp, b0pp, *_ = _meeus_libration_angles(T, lamH - dpsi * _R2D, betaH)
    return Librations(l_optical_deg=_out(lp), b_optical_deg=_out(bp), l_deg=_out(_wrap180(l_tot)),
                      b_deg=_out(b_tot), axis_pa_deg=_out(np.mod(P * _R2D, 360.0)),
                      sub_solar_lon_deg=_out(_wrap180(l0p + l0pp)),
                      sub_solar_lat_deg=_out(b0p + b0pp))


def _wrap180(x):
    return np.mod(np.asarray(x) + 180.0, 360.0) - 180.0


@dataclass(frozen=True, eq=False)
class MoonGeometry:
    """The Moon as seen by an observer: position, phase, orientation (vectorised over times).

    All angles in degrees; scalars for one instant, arrays of the time shape otherwise.

    Attributes
    ----------
    altitude_deg, azimuth_deg : geometric (unrefracted) apparent topocentric altitude, and
        azimuth from north through east.
    distance_km : observer–Moon centre distance (topocentric), km.
    geocentric_distance_km : Earth centre–Moon centre distance, km.
    sun_distance_km : Moon–Sun distance, km.
    phase_angle_deg : Sun–Moon–observer angle α (0 = full).
    illuminated_fraction : k = (1 + cos α)/2 (Meeus 48.1).
    elongation_deg : apparent Sun–Moon angular separation seen by the observer.
    bright_limb_pa_deg : position angle χ of the midpoint of the bright limb, from celestial
        north of date through east (Meeus 48.5, in vector form).
    axis_pa_deg : position angle of the lunar north pole, from celestial north through east.
    parallactic_angle_deg : position angle of the zenith at the Moon, from celestial north
        through east (Meeus 14.1: positive west of the meridian).
    sub_observer_lon_deg, sub_observer_lat_deg : selenographic longitude (east +) and latitude
        of the sub-observer point (topocentric total libration: optical + physical + diurnal).
    sub_solar_lon_deg, sub_solar_lat_deg : selenographic position of the sub-solar point.
    enu : (..., 3) unit vector to the Moon, East-North-Up.
    sun_enu : (..., 3) unit vector to the Sun, East-North-Up (apparent, geometric).
    selenographic_to_enu : (..., 3, 3) rotation taking Moon body-fixed vectors (see
        :func:`moon_body_rotation`) to the local East-North-Up frame.
    """

    phase_angle_deg: Any
    illuminated_fraction: Any
    bright_limb_pa_deg: Any
    distance_km: Any
    geocentric_distance_km: Any
    sun_distance_km: Any
    elongation_deg: Any
    sub_observer_lon_deg: Any
    sub_observer_lat_deg: Any
    sub_solar_lon_deg: Any
    sub_solar_lat_deg: Any
    axis_pa_deg: Any
    parallactic_angle_deg: Any
    altitude_deg: Any
    azimuth_deg: Any
    enu: np.ndarray
    sun_enu: np.ndarray
    selenographic_to_enu: np.ndarray


def _position_angle(target, at):
    """Position angle (rad) of direction ``target`` around direction ``at``: north through east.

    Both in an equatorial frame whose z axis is the celestial pole (here CIRS: the CIP).
    """
    zhat = np.array([0.0, 0.0, 1.0])
    east = _unit(np.cross(np.broadcast_to(zhat, at.shape), at))
    north = np.cross(at, east)
    return np.arctan2(np.sum(target * east, axis=-1), np.sum(target * north, axis=-1))


def _latlon(v):
    lon, lat = erfa.c2s(v)
    return _wrap180(lon * _R2D), lat * _R2D


def moon_geometry(time, lat_deg, lon_deg, elevation_m=0.0, *, geocentric=False) -> MoonGeometry:
    """Phase, brightness geometry, librations and orientation of the Moon for an observer.

    Parameters
    ----------
    time : str, datetime, datetime64, sequence or Time
        UTC instant(s).
    lat_deg, lon_deg, elevation_m : float or array_like
        Observer: geodetic latitude (north +), longitude (east +), height above WGS84 (m).
    geocentric : bool
        View from the Earth's centre (as Meeus' examples): distances, phase, librations and
        position angles then refer to the geocentre; altitude, azimuth and the parallactic
        angle are those of the geocentric direction in the site's horizon frame.

    Returns
    -------
    MoonGeometry

    Notes
    -----
    The Moon from ``erfa.moon98`` at the light-emission time seen from the observer, the Sun
    from ``erfa.epv00`` at the same instant (the Sun's barycentric motion during the 8 min
    Sun-Moon light time is 6 km, negligible). The phase angle and the sub-observer and sub-solar
    points use directions in the Moon's rest frame (first-order aberration by the Moon's
    barycentric velocity, ~20"), which is the frame of the surface's BRDF and the geometry of
    Meeus ch. 48. Position angles come from the apparent (aberrated) directions seen by the
    observer in the CIRS frame, whose pole is the celestial pole of date. The lunar frame is
    Meeus' (ch. 53, :func:`moon_body_rotation`) at the emission time, so the sub-observer point
    includes the diurnal libration (up to 1°).
    """
    fr = _frame(time, lat_deg, lon_deg, elevation_m, geocentric=geocentric)
    t = fr.time
    p_m, pb_m, sunb, tau_m, ppr_m = _observe("moon", fr)
    _, _, _, _, ppr_s = _observe("sun", fr)
    to_obs = -p_m
    to_sun = sunb - pb_m
    d_obs = np.linalg.norm(to_obs, axis=-1)
    d_sun = np.linalg.norm(to_sun, axis=-1)
    # Directions in the Moon's rest frame (first-order aberration by the Moon's barycentric
    # velocity β = v/c, about 1e-4): the incoming sunlight comes from b + β⊥, the light that
    # reaches the observer leaves along n − β⊥. This is the frame the BRDF angles live in; it
    # moves the phase angle and the sub-solar point by up to ~40" against BCRS vectors.
    pvh, pvb = _quiet(erfa.epv00, fr.tdb1, fr.tdb2 - tau_m)
    beta = (pvb["v"] + erfa.moon98(fr.tdb1, fr.tdb2 - tau_m)["v"]) / C_AU_PER_DAY
    n_obs = to_obs / d_obs[..., None]
    n_sun = to_sun / d_sun[..., None]
    n_obs = _unit(n_obs - beta + np.sum(n_obs * beta, axis=-1, keepdims=True) * n_obs)
    n_sun = _unit(n_sun + beta - np.sum(n_sun * beta, axis=-1, keepdims=True) * n_sun)
    cos_i = np.sum(n_obs * n_sun, axis=-1)
    phase = np.arccos(np.clip(cos_i, -1.0, 1.0))
    # Selenographic coordinates at the emission time.
    rot = _moon_rotation_tt(t.tt1, t.tt2 - tau_m)
    so_lon, so_lat = _latlon(_apply(rot, n_obs))
    ss_lon, ss_lat = _latlon(_apply(rot, n_sun))
    # Position angles in CIRS (pole = CIP).
    m_c = _apply(fr.bpn, ppr_m)
    s_c = _apply(fr.bpn, ppr_s)
    pole_c = _apply(fr.bpn, np.swapaxes(rot, -1, -2)[..., :, 2])
    zen_c = np.swapaxes(fr.cirs_to_enu, -1, -2)[..., :, 2]
    zen_c = np.broadcast_to(zen_c, m_c.shape)
    chi = _position_angle(s_c, m_c)
    axis_pa = _position_angle(pole_c, m_c)
    q = _position_angle(zen_c, m_c)
    elong = np.arccos(np.clip(np.sum(m_c * s_c, axis=-1), -1.0, 1.0))
    enu = _apply(fr.gcrs_to_enu, ppr_m)
    sun_enu = _apply(fr.gcrs_to_enu, ppr_s)
    alt, az = enu_to_altaz(enu)
    geo = erfa.moon98(fr.tdb1, fr.tdb2 - tau_m)["p"]
    deg = lambda x: _out(np.mod(x * _R2D, 360.0))  # noqa: E731
    return MoonGeometry(
        phase_angle_deg=_out(phase * _R2D),
        illuminated_fraction=_out(0.5 * (1.0 + np.cos(phase))),
        bright_limb_pa_deg=deg(chi),
        distance_km=_out(d_obs * AU_KM),
        geocentric_distance_km=_out(np.linalg.norm(geo, axis=-1) * AU_KM),
        sun_distance_km=_out(d_sun * AU_KM),
        elongation_deg=_out(elong * _R2D),
        sub_observer_lon_deg=_out(so_lon),
        sub_observer_lat_deg=_out(so_lat),
        sub_solar_lon_deg=_out(ss_lon),
        sub_solar_lat_deg=_out(ss_lat),
        axis_pa_deg=deg(axis_pa),
        parallactic_angle_deg=_out(_wrap180(q * _R2D)),
        altitude_deg=_out(alt),
        azimuth_deg=_out(az),
        enu=enu,
        sun_enu=sun_enu,
        selenographic_to_enu=fr.gcrs_to_enu @ np.swapaxes(rot, -1, -2),
    )


# ---------------------------------------------------------------------------------------------
# Summary for the command line
# ---------------------------------------------------------------------------------------------


def moon_magnitude_fallback(geom: MoonGeometry):
    """Lunar V magnitude and illuminance from the measured phase curve (fallback photometry).

    m = −12.73 + 0.026|α| + 4e-9 α⁴ (α in degrees; Krisciunas & Schaefer 1991, after Allen) at the
    mean distance 384 400 km and 1 au from the Sun, corrected by 5 log10(d / 384 400 km) and
    5 log10(r / 1 au); E = 2.54e-6 · 10^(−0.4 m) lux (normal incidence, outside the atmosphere).

    Returns
    -------
    magnitude_v, illuminance_lux
    """
    a = np.abs(np.asarray(geom.phase_angle_deg, dtype=float))
    m = (-12.73 + 0.026 * a + 4e-9 * a ** 4
         + 5.0 * np.log10(np.asarray(geom.distance_km) / MOON_MEAN_DISTANCE_KM)
         + 5.0 * np.log10(np.asarray(geom.sun_distance_km) / AU_KM))
    return _out(m), _out(STAR_LUX_AT_V0 * 10.0 ** (-0.4 * m))


def _moon_photometry(geom):
    """Use render_stub.moon's photometry when it provides it, else the fallback curve."""
    try:
        from render_stub import moon as moon_mod  # optional: the photometry engineer's module
    except ImportError:
        moon_mod = None
    f_mag = getattr(moon_mod, "moon_magnitude_v", None)
    f_lux = getattr(moon_mod, "moon_illuminance_lux", None)
    if f_mag is None and f_lux is None:
        m, e = moon_magnitude_fallback(geom)
        return float(m), float(e), "fallback: Krisciunas & Schaefer 1991 phase curve"
    if f_mag is not None:
        m = float(_call_photometry(f_mag, geom))
        e = (float(_call_photometry(f_lux, geom)) if f_lux is not None
             else STAR_LUX_AT_V0 * 10 ** (-0.4 * m))
    else:
        e = float(_call_photometry(f_lux, geom))
        m = -2.5 * math.log10(e / STAR_LUX_AT_V0)
    return m, e, "render_stub.moon"


# MoonGeometry fields a photometry function may take as keyword arguments.
_MOON_PHOTOMETRY_FIELDS = ("phase_angle_deg", "distance_km", "sun_distance_km",
                           "sub_observer_lon_deg", "sub_observer_lat_deg", "sub_solar_lon_deg",
                           "sub_solar_lat_deg", "axis_pa_deg")


def _call_photometry(func, geom):
    """Call ``func(geom)`` or, for a keyword interface, ``func(phase_angle_deg=..., ...)``."""
    params = inspect.signature(func).parameters.values()
    if any(p.kind in (p.POSITIONAL_ONLY, p.POSITIONAL_OR_KEYWORD, p.VAR_POSITIONAL)
           for p in params):
        return func(geom)
    names = {p.name for p in params if p.kind == p.KEYWORD_ONLY}
    takes_any = any(p.kind == p.VAR_KEYWORD for p in params)
    fields = _MOON_PHOTOMETRY_FIELDS[:-1] if takes_any else _MOON_PHOTOMETRY_FIELDS
    return func(**{k: float(getattr(geom, k)) for k in fields if takes_any or k in names})


def _r(x, nd=6):
    return round(float(x), nd)


def ephemeris(time_iso: str, lat_deg, lon_deg, elevation_m=0.0, refraction=True,
              stars: Mapping[int, tuple] | None = None) -> dict:
    """Positions and brightness of the Sun, Moon, planets and given stars for one instant.

    Parameters
    ----------
    time_iso : str
        ISO 8601 time (UTC, ``Z``, or with an offset).
    lat_deg, lon_deg, elevation_m : float
        Observer (geodetic WGS84; east longitude positive; metres).
    refraction : bool
        Refract the altitudes (Sæmundsson; standard-atmosphere pressure at the elevation,
        10 °C). The renderer uses geometric directions; this is for people.
    stars : dict, optional
        ``{hip: (ra_deg, dec_deg, vmag, b_v)}`` with ICRS J2000 coordinates.

    Returns
    -------
    dict
        JSON-able: ``time_utc`` (ISO, Z), ``observer`` ({lat_deg, lon_deg, elevation_m}),
        ``sun``, ``moon``, ``planets`` (by lower-case name), ``stars`` (keyed ``"HIP <n>"``).
        Sun, Moon and planets carry ``altitude_deg``, ``azimuth_deg`` (north through east),
        ``distance_km``, ``magnitude_v``; the Moon also ``phase_angle_deg``,
        ``illuminated_fraction``, ``bright_limb_pa_deg``, librations, ``illuminance_lux`` and
        ``magnitude_source``; stars ``altitude_deg``, ``azimuth_deg``, ``magnitude_v``, ``b_v``.
    """
    from render_stub import planets as planets_mod

    if not isinstance(time_iso, str):
        raise ValueError(f"time_iso must be an ISO 8601 string, got {type(time_iso).__name__}")
    t = parse_time(time_iso)
    lat, lon, h = (float(v) for v in _check_observer(lat_deg, lon_deg, elevation_m))
    kw = dict(refraction=refraction)
    sun = sun_position(t, lat, lon, h, **kw)
    geom = moon_geometry(t, lat, lon, h)
    moon_alt = _refract(np.asarray(geom.altitude_deg), refraction, h, None, 10.0)
    m_mag, m_lux, m_src = _moon_photometry(geom)
    result = {
        "time_utc": t.iso,
        "observer": {"lat_deg": lat, "lon_deg": lon, "elevation_m": h},
        "sun": {
            "altitude_deg": _r(sun.altitude_deg),
            "azimuth_deg": _r(sun.azimuth_deg),
            "distance_km": _r(sun.distance_km, 1),
            "magnitude_v": _r(SUN_V_MAG_1AU + 5.0 * math.log10(sun.distance_km / AU_KM), 3),
            "b_v": SUN_B_V,
        },
        "moon": {
            "altitude_deg": _r(moon_alt),
            "azimuth_deg": _r(geom.azimuth_deg),
            "distance_km": _r(geom.distance_km, 1),
            "magnitude_v": _r(m_mag, 3),
            "magnitude_source": m_src,
            "illuminance_lux": float(f"{m_lux:.4g}"),
            "phase_angle_deg": _r(geom.phase_angle_deg, 4),
            "illuminated_fraction": _r(geom.illuminated_fraction, 5),
            "bright_limb_pa_deg": _r(geom.bright_limb_pa_deg, 3),
            "axis_pa_deg": _r(geom.axis_pa_deg, 3),
            "parallactic_angle_deg": _r(geom.parallactic_angle_deg, 3),
            "libration_lon_deg": _r(geom.sub_observer_lon_deg, 3),
            "libration_lat_deg": _r(geom.sub_observer_lat_deg, 3),
            "sub_solar_lon_deg": _r(geom.sub_solar_lon_deg, 3),
            "sub_solar_lat_deg": _r(geom.sub_solar_lat_deg, 3),
            "b_v": MOON_B_V,
        },
        "planets": {},
        "stars": {},
    }
    for name in planets_mod.PLANETS:
        pp = planets_mod.planet_position(name, t, lat, lon, h, **kw)
        result["planets"][name] = {
            "altitude_deg": _r(pp.altitude_deg),
            "azimuth_deg": _r(pp.azimuth_deg),
            "distance_km": _r(pp.distance_km, 0),
            "magnitude_v": _r(pp.magnitude_v, 2),
            "phase_angle_deg": _r(pp.phase_angle_deg, 3),
            "illuminated_fraction": _r(pp.illuminated_fraction, 4),
            "b_v": pp.b_v,
        }
    if stars:
        keys = list(stars.keys())
        vals = [tuple(stars[k]) for k in keys]
        for k, v in zip(keys, vals):
            if len(v) != 4:
                raise ValueError(f"star {k!r}: expected (ra_deg, dec_deg, vmag, b_v), got {v!r}")
        arr = np.array([v[:2] for v in vals], dtype=float)
        alt, az = star_altaz(arr[:, 0], arr[:, 1], t, lat, lon, h, refraction=refraction)
        for k, v, a, z in zip(keys, vals, alt, az):
            label = str(k) if str(k).upper().startswith("HIP") else f"HIP {int(k)}"
            result["stars"][label] = {"altitude_deg": _r(a), "azimuth_deg": _r(z),
                                      "magnitude_v": float(v[2]), "b_v": float(v[3])}
    return result


def format_ephemeris_table(result: dict) -> str:
    """Readable text table of an :func:`ephemeris` result."""
    obs = result["observer"]
    lines = [
        f"time (UTC): {result['time_utc']}",
        f"observer: latitude {obs['lat_deg']:+.5f} deg, longitude {obs['lon_deg']:+.5f} deg "
        f"(east +), elevation {obs['elevation_m']:.0f} m (WGS84)",
        "azimuth: degrees from north through east; altitude: degrees above the horizon",
        "",
        f"{'object':<14}{'alt deg':>10}{'az deg':>10}{'distance km':>16}{'V mag':>8}",
        "-" * 58,
    ]

    def row(name, d):
        dist = d.get("distance_km")
        ds = f"{dist:>16.6g}" if dist is not None else f"{'':>16}"
        lines.append(f"{name:<14}{d['altitude_deg']:>10.3f}{d['azimuth_deg']:>10.3f}{ds}"
                     f"{d['magnitude_v']:>8.2f}")

    row("Sun", result["sun"])
    row("Moon", result["moon"])
    for name, d in result["planets"].items():
        row(name.capitalize(), d)
    for name, d in result["stars"].items():
        row(name, d)
    m = result["moon"]
    lines += [
        "",
        f"Moon: phase angle {m['phase_angle_deg']:.2f} deg, "
        f"illuminated {100 * m['illuminated_fraction']:.1f} %, "
        f"bright limb PA {m.get('bright_limb_pa_deg', float('nan')):.1f} deg, "
        f"illuminance {m.get('illuminance_lux', float('nan')):.3g} lx "
        f"({m.get('magnitude_source', '')})",
    ]
    if "libration_lon_deg" in m:
        lines.append(f"Moon libration: lon {m['libration_lon_deg']:+.2f} deg, "
                     f"lat {m['libration_lat_deg']:+.2f} deg; axis PA {m['axis_pa_deg']:.2f} deg")
    return "\n".join(lines) + "\n"
