"""Physical constants (SI). Sources: WGS-84 / EGM-96 for the Earth, IAU 2015 for the Sun,
IERS conventions for the Earth's rotation rate."""

MU_EARTH_M3_S2 = 3.986004418e14
R_EARTH_M = 6378137.0
J2_EARTH = 1.08262668e-3
OMEGA_EARTH_RAD_S = 7.2921150e-5
R_SUN_M = 6.957e8
R_MOON_M = 1.7374e6
AU_M = 1.495978707e11
#: Solar radiation pressure at 1 AU, N/m^2 (1361 W/m^2 / c); Montenbruck & Gill sec. 3.4.
SOLAR_PRESSURE_1AU_N_M2 = 4.54e-6
