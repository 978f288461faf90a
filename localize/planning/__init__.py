"""Plan a site before labelling it: where single-frame localization will work, why not, and where new
landmarks would fix it (``lwb plan-site``).

:mod:`.views` projects the landmarks from many poses at once; :mod:`.predict` says per pose what the
associator would make of one frame (boxes, Cramer-Rao bound, look-alike poses from :mod:`.lookalikes`);
:mod:`.grid` runs it over every free floor cell and heading; :mod:`.placement` adds landmarks from a
catalogue; :mod:`.outputs` writes the maps, the CSV and the HTML page. Torch-free.
"""

from .predict import Prediction, predict_poses
from .settings import PlanSettings

__all__ = ["PlanSettings", "Prediction", "predict_poses"]
