"""
Hydraulic oil properties versus temperature.

The paper (section 3.1) attributes the CEVA's cold sluggishness to oil viscosity; it names no oil.
The default is an ISO 3448 VG 32 mineral hydraulic oil with viscosity index 100: kinematic
viscosity 32.0 mm^2/s at 40 degC (the VG 32 mid-point, ISO 3448) and 5.4 mm^2/s at 100 degC (the
100 degC viscosity of a VI 100 oil of that grade, ASTM D2270 tables), density 870 kg/m^3 at
15 degC, and isentropic tangent bulk modulus 1.6 GPa at 40 degC (typical mineral HM/HLP oil).

Viscosity follows the Walther equation of ASTM D341:
``log10(log10(nu + 0.7)) = A - B log10(T)``, nu in mm^2/s (cSt), T in kelvin, with A and B from the
two cited points. Valid for the whole bench range, -20 degC to 100 degC (ASTM D341 is valid well
beyond that for mineral oils as long as the oil is above its cloud point).
"""

from dataclasses import dataclass
import math

from ceva_ros.core.paramspec import ParamSpec, spec_table, validate

OIL_SPECS = spec_table([
    ParamSpec('name', 'ISO VG 32 mineral hydraulic oil, VI 100', '', 'oil designation'),
    ParamSpec('nu40_mm2_s', 32.0, 'mm^2/s', 'kinematic viscosity at 40 degC (ISO 3448 VG 32)',
              low=1.0, high=1000.0),
    ParamSpec('nu100_mm2_s', 5.4, 'mm^2/s', 'kinematic viscosity at 100 degC (VI 100, D2270)',
              low=0.5, high=200.0),
    ParamSpec('density15_kg_m3', 870.0, 'kg/m^3', 'density at 15 degC', low=600.0, high=1200.0),
    ParamSpec('expansion_per_k', 6.5e-4, '1/K', 'volumetric thermal expansion coefficient',
              low=0.0, high=2e-3),
    ParamSpec('bulk_modulus40_pa', 1.6e9, 'Pa', 'isentropic tangent bulk modulus at 40 degC',
              low=1e7, high=5e9, low_exclusive=True),
    ParamSpec('bulk_modulus_temp_coeff_per_k', 5.0e-3, '1/K',
              'relative decrease of bulk modulus per kelvin', low=0.0, high=0.02),
    ParamSpec('t_min_c', -20.0, 'degC', 'lowest temperature the model is valid for',
              low=-60.0, high=0.0),
    ParamSpec('t_max_c', 100.0, 'degC', 'highest temperature the model is valid for',
              low=60.0, high=200.0),
])


@dataclass(frozen=True)
class OilModel:
    """
    Temperature-dependent oil: Walther (ASTM D341) viscosity, linear density and bulk modulus.

    All inputs and outputs in SI except the cited viscosities (mm^2/s as datasheets give them).
    """

    name: str = OIL_SPECS['name'].default
    nu40_mm2_s: float = OIL_SPECS['nu40_mm2_s'].default
    nu100_mm2_s: float = OIL_SPECS['nu100_mm2_s'].default
    density15_kg_m3: float = OIL_SPECS['density15_kg_m3'].default
    expansion_per_k: float = OIL_SPECS['expansion_per_k'].default
    bulk_modulus40_pa: float = OIL_SPECS['bulk_modulus40_pa'].default
    bulk_modulus_temp_coeff_per_k: float = OIL_SPECS['bulk_modulus_temp_coeff_per_k'].default
    t_min_c: float = OIL_SPECS['t_min_c'].default
    t_max_c: float = OIL_SPECS['t_max_c'].default

    def __post_init__(self):
        validate(OIL_SPECS, self.__dict__)
        if not self.nu100_mm2_s < self.nu40_mm2_s:
            raise ValueError(
                f'parameter nu100_mm2_s={self.nu100_mm2_s!r} must be below '
                f'nu40_mm2_s={self.nu40_mm2_s!r}: viscosity falls with temperature')

    def check_temperature(self, temp_c: float, name: str = 'oil_temp_c') -> float:
        """Return ``temp_c`` as float, or raise ``ValueError`` outside the model's range."""
        t = float(temp_c)
        if not (self.t_min_c <= t <= self.t_max_c):  # also refuses NaN
            raise ValueError(
                f'parameter {name}={temp_c!r} out of range: allowed '
                f'[{self.t_min_c:g}, {self.t_max_c:g}] degC for oil {self.name}')
        return t

    def _walther(self):
        z = lambda nu: math.log10(math.log10(nu + 0.7))  # noqa: E731
        t1, t2 = 313.15, 373.15
        b = (z(self.nu40_mm2_s) - z(self.nu100_mm2_s)) / (math.log10(t2) - math.log10(t1))
        a = z(self.nu40_mm2_s) + b * math.log10(t1)
        return a, b

    def kinematic_viscosity(self, temp_c: float) -> float:
        """Kinematic viscosity nu(T) in m^2/s (ASTM D341 Walther equation)."""
        t = self.check_temperature(temp_c)
        a, b = self._walther()
        nu_cst = 10.0 ** (10.0 ** (a - b * math.log10(t + 273.15))) - 0.7
        return nu_cst * 1e-6

    def density(self, temp_c: float) -> float:
        """Density rho(T) in kg/m^3, linear thermal expansion from 15 degC."""
        t = self.check_temperature(temp_c)
        return self.density15_kg_m3 / (1.0 + self.expansion_per_k * (t - 15.0))

    def dynamic_viscosity(self, temp_c: float) -> float:
        """Dynamic viscosity mu(T) = rho nu in Pa s."""
        return self.density(temp_c) * self.kinematic_viscosity(temp_c)

    def bulk_modulus(self, temp_c: float) -> float:
        """Bulk modulus beta(T) in Pa (linear in temperature around 40 degC)."""
        t = self.check_temperature(temp_c)
        return self.bulk_modulus40_pa * max(
            0.2, 1.0 - self.bulk_modulus_temp_coeff_per_k * (t - 40.0))
