"""Every text the artist reads, in one place (labels, tooltips, reports)."""

CATEGORY = "FaceSynth"

SYSTEM_INFO_LABEL = "System Info"
SYSTEM_INFO_TIP = "Report the FaceSynth core version and where numpy and scipy are loaded from"
SYSTEM_INFO_REPORT = "FaceSynth core {core}; numpy {numpy}; scipy {scipy} from {scipy_path}"

PANEL_MAIN = "FaceSynth"
