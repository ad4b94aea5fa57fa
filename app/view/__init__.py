"""The 3D view (viser) drawn in the simulation process: the scene, the controls, the charts and
the pacer that keeps the view's rate under the loop's."""
