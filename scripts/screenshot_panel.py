"""Take a real-window screenshot of the PoseSynth sidebar panel (docs/addon_panel.png).

    apt-get install xvfb xdotool   # once
    blender -b --factory-startup --python-expr "import bpy; bpy.ops.wm.save_as_mainfile(filepath='/tmp/empty.blend')"
    xvfb-run -a -s "-screen 0 1600x1000x24" blender --factory-startup /tmp/empty.blend \
        --python scripts/screenshot_panel.py -- OUT.png

Runs in a windowed Blender (3.4 under Xvfb here; opening a file skips the splash): enables
the add-on from this checkout, builds a mannequin, opens the 3D view's sidebar, clicks its
PoseSynth tab (xdotool), waits for the UI to draw, saves a screenshot and quits.
"""

import sys
from pathlib import Path

import bpy

REPO = Path(__file__).resolve().parent.parent
OUT = Path(sys.argv[sys.argv.index("--") + 1] if "--" in sys.argv else REPO / "docs" / "addon_panel.png")
sys.path.insert(0, str(REPO))
from datagen.blender.bootstrap import ensure_dependencies  # noqa: E402

ensure_dependencies()  # the project's .venv (numpy, OpenCV) on sys.path, as for every Blender entry script
import addon  # noqa: E402

addon.register()
from datagen.blender.mannequin import build_mannequin  # noqa: E402

for obj in list(bpy.data.objects):
    if obj.type == "MESH":
        bpy.data.objects.remove(obj)
build_mannequin()
area = next(a for a in bpy.context.screen.areas if a.type == "VIEW_3D")
space = area.spaces.active
space.show_region_ui = True
region = next(r for r in area.regions if r.type == "WINDOW")
with bpy.context.temp_override(area=area, region=region):
    bpy.ops.view3d.view_all()
ui = next(r for r in area.regions if r.type == "UI")
try:
    ui.active_panel_category = "PoseSynth"
except (AttributeError, TypeError):
    pass


def click_tab() -> None:
    """Click the sidebar's PoseSynth tab (the vertical tab strip at the right edge of the UI region)."""
    import subprocess

    win = bpy.context.window
    tab_x = ui.x + ui.width - 10
    tab_y = win.height - (ui.y + ui.height) + 125  # third tab (Tool, View, PoseSynth) from the top
    subprocess.run(["xdotool", "mousemove", str(tab_x), str(tab_y), "click", "1"], check=False)
    with bpy.context.temp_override(area=area, region=region):
        bpy.ops.view3d.view_all()
    bpy.app.timers.register(shoot, first_interval=1.5)


#: The part of the 1600 x 1000 window the picture keeps (x0, y0, x1, y1 pixels): viewport edge, sidebar, outliner.
CROP = (700, 0, 1600, 860)


def shoot() -> None:
    import cv2

    bpy.ops.screen.screenshot(filepath=str(OUT))
    img = cv2.imread(str(OUT))
    x0, y0, x1, y1 = CROP
    cv2.imwrite(str(OUT), img[y0:y1, x0:x1], [cv2.IMWRITE_PNG_COMPRESSION, 9])
    print(f"wrote {OUT}")
    bpy.ops.wm.quit_blender()


def later() -> None:
    bpy.app.timers.register(click_tab, first_interval=0.5)


bpy.app.timers.register(later, first_interval=2.0)
