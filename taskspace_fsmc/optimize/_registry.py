"""The optimizers by the names ``tune --optimizer`` takes."""

from taskspace_fsmc.optimize import OPTIMIZER_NAMES
from taskspace_fsmc.optimize._bat import bat
from taskspace_fsmc.optimize._cmaes import cmaes
from taskspace_fsmc.optimize._de import de
from taskspace_fsmc.optimize._random_search import random_search
from taskspace_fsmc.optimize._samba import samba

OPTIMIZERS = dict(zip(OPTIMIZER_NAMES, (samba, bat, cmaes, de, random_search), strict=True))
