"""Pictures of THO's 4D results, drawn without OpenGL.

- :mod:`.raster` -- the numpy z-buffer rasteriser (also renders the synthetic world);
- :mod:`.render` -- human and object meshes shaded over a frame or a plain background;
- :mod:`.cameras` -- the side camera that shows the reconstruction from another viewpoint;
- :mod:`.contact` -- SCAT's HI cross-attention as a heatmap on the human mesh (paper Fig. 5);
- :mod:`.trajectory` -- object and pelvis translations over time;
- :mod:`.video` -- mp4 writing.

The package imports nothing itself, so that the synthetic world's use of :mod:`.raster` does not
pay for matplotlib or ffmpeg.
"""
