"""Showing things in a notebook, for every renderer of the package (grid worlds, DeepTraffic,
driving): where a widget frontend runs and where it does not.

* :func:`in_notebook`: whether the code runs inside a Jupyter kernel;
* :class:`LiveFigure`: controls above a matplotlib figure redrawn when they change;
* :class:`PicturePlayer`: play / pause and a slider over pictures rendered on demand, shown at
  their natural size (the DeepTraffic and driving players are built on it);
* :func:`float_slider`: the widgets' slider; :func:`figure_png`, :func:`png_size`: a figure as
  PNG bytes, and a PNG's size.

A widget's display data carries a static PNG of its current picture next to the widget view:
where no widget frontend runs (a notebook executed by nbconvert, nbclient or nbval, or viewed
on GitHub or nbviewer) that picture shows instead, and every frontend shows the richest form it
can render. A notebook saved from JupyterLab and reopened without its kernel shows the widgets'
last pictures when JupyterLab saves the widget state (the setting coursekit installs,
``share/jupyter/lab/settings/overrides.d/coursekit.json``), instead of "Error displaying
widget: model not found".
"""

from __future__ import annotations

import base64
import io

import ipywidgets as widgets
import matplotlib.pyplot as plt
from IPython.display import Image, display

__all__ = ["LiveFigure", "PicturePlayer", "figure_png", "float_slider", "in_notebook", "png_size"]


def in_notebook() -> bool:
    """True inside a Jupyter kernel (where widgets can be shown), False in a script."""
    try:
        from IPython import get_ipython
    except ImportError:  # pragma: no cover
        return False
    shell = get_ipython()
    return shell is not None and hasattr(shell, "kernel")


class LiveFigure(widgets.VBox):
    """Controls above an Output widget that shows ``draw(**values of the controls)``.

    ``draw`` returns a matplotlib Figure; it is redrawn whenever a control changes. Each
    drawing is rendered once, to a PNG that the Output shows and that also stands in for the
    whole widget where no widget frontend runs. ``fallback`` (optional) is a function
    returning another Figure to stand in instead, for example several settings side by side.
    """

    def __init__(self, draw, controls: dict, header=None, fallback=None):
        self.draw, self.controls, self.png = draw, controls, b""
        self.fallback_png = figure_png(fallback()) if fallback is not None else None
        output = widgets.interactive_output(self._show, controls)  # draws once right away
        super().__init__([header or widgets.VBox(list(controls.values())), output])

    def _show(self, **values):
        self.png = figure_png(self.draw(**values))
        display(Image(self.png))

    def _repr_mimebundle_(self, **kwargs):
        bundle = super()._repr_mimebundle_(**kwargs)
        png = self.fallback_png if self.fallback_png is not None else self.png
        bundle["image/png"] = base64.b64encode(png).decode("ascii")
        return bundle


def png_size(png: bytes) -> tuple[int, int]:
    """(width, height) in pixels of PNG bytes (from its IHDR header)."""
    if png[:8] != b"\x89PNG\r\n\x1a\n" or len(png) < 24:
        raise ValueError("not PNG data")
    return int.from_bytes(png[16:20], "big"), int.from_bytes(png[20:24], "big")


class PicturePlayer(widgets.VBox):
    """A play button and a slider over pictures ``render(k, **values of the controls) -> PNG
    bytes``, k = 0 .. frames - 1, with optional extra ``controls`` (name -> widget, e.g. a
    Dropdown) below them; the play button advances one picture every ``interval`` ms.

    The picture is shown at its natural size, one PNG pixel per CSS pixel (narrower only if
    the cell is narrower than it), never stretched to the cell's width; where no widget
    frontend runs, the current picture stands in for the whole widget.
    """

    def __init__(self, render, frames: int, interval: int, controls: dict | None = None,
                 description: str = "picture"):
        self.render, self.controls = render, dict(controls or {})
        self.play = widgets.Play(value=0, min=0, max=frames - 1, step=1, interval=interval)
        self.slider = widgets.IntSlider(value=0, min=0, max=frames - 1,
                                        description=description)
        widgets.jslink((self.play, "value"), (self.slider, "value"))
        first = self._render()
        width, _ = png_size(first)
        # width in px and height auto: the natural size, scaled down (never up, never out of
        # proportion) by the Image's max-width: 100% in a narrow cell
        self.image = widgets.Image(value=first, format="png",
                                   layout=widgets.Layout(width=f"{width}px", height="auto"))
        for control in (self.slider, *self.controls.values()):
            control.observe(self._refresh, names="value")
        super().__init__([widgets.HBox([self.play, self.slider]), *self.controls.values(),
                          self.image], layout=widgets.Layout(align_items="flex-start"))

    def _render(self) -> bytes:
        return self.render(self.slider.value,
                           **{name: c.value for name, c in self.controls.items()})

    def _refresh(self, _=None):
        self.image.value = self._render()

    def _repr_mimebundle_(self, **kwargs):
        bundle = super()._repr_mimebundle_(**kwargs)
        bundle["image/png"] = base64.b64encode(self.image.value).decode("ascii")
        return bundle


def figure_png(fig) -> bytes:
    """A Figure as PNG bytes (the figure is closed)."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    return buffer.getvalue()


def float_slider(description, low, high, step, value, fmt):
    """A slider of floats from ``low`` to ``high`` that redraws on release, labelled
    ``description``, its value shown with ``fmt``."""
    return widgets.FloatSlider(value=value, min=low, max=high, step=step, readout_format=fmt,
                               description=description, continuous_update=False,
                               style={"description_width": "8em"},
                               layout={"width": "32em"})
