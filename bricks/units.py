"""Units: the package works in millimetres, mm² and mm³; names say otherwise (``volume_ml``)."""

MM3_PER_ML = 1000.0


def ml_to_mm3(volume_ml: float) -> float:
    """Millilitres to cubic millimetres: ``ml_to_mm3(60) == 60000.0``."""
    return float(volume_ml) * MM3_PER_ML


def mm3_to_ml(volume_mm3: float) -> float:
    """Cubic millimetres to millilitres: ``mm3_to_ml(60000) == 60.0``."""
    return float(volume_mm3) / MM3_PER_ML
