"""The charts panel's charts, one class each: built from the GUI (in the tab that is open when
it is made) and drawn by ``update(...)`` with the data it shows. A new chart is a file here and
a line in :meth:`app.view.gui.ViewerGui._add_charts` (and its update in ``_draw_panels``)."""
