"""diffeoflow: globally stable dynamical systems learned from demonstrations.

A fitted model is a vector field f(x) = -J_d(x)^-1 A (d(x) - d(x*)) whose map d
is the time-T flow of a learned field; it reproduces the demonstrations and
converges to the goal x* from anywhere the certificate covers.

    import diffeoflow
    model = diffeoflow.fit(shape="Angle", data_dir="/path/to/lasa")
    f = model.velocity(points)          # (n, d) -> (n, d)
    certificate = model.certify()
    model.save("angle.json")
    same = diffeoflow.load("angle.json")

Keys of `fit` are the command line's (`diffeoflow fit --help`, README),
checked by the same code. Points are in the model's coordinates (for LASA
shapes, the normalised coordinates the demonstrations are fitted in).
"""
from ._core import FitStopped, InputError, NumericalError, code_version
from .model import Certificate, Model, fit, fit_keys, load
from . import demos, lasa, metrics, sweep

__version__ = "0.1.0"
__all__ = ["Certificate", "FitStopped", "InputError", "Model", "NumericalError", "code_version", "demos",
           "fit", "fit_keys", "lasa", "load", "metrics", "sweep"]
