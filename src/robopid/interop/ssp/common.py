"""What every part of the SSP interop shares: names, namespaces, the error."""

from __future__ import annotations

from robopid.errors import RobopidError

STIMULUS_COMPONENT = "stimuli"
_STIM_MODEL = "RobopidStimuli"
_ANNOTATION_TYPE = "org.robopid.experiment"
_NS_ROBOPID = "urn:robopid:ssp:1"
#: The Open Simulation Platform's SSP annotations (libcosim reads its fixed step from them).
_NS_OSP = "http://opensimulationplatform.com/SSP/OSPAnnotations"
#: The whole system's parameter set in the archive, names ``component.variable`` (for fmpy).
PARAMETER_SET_FILE = "resources/parameters.ssv"
_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
}


class SspError(RobopidError, ValueError):
    """A scenario that cannot be exported to SSP, or an SSP archive that cannot be run."""
