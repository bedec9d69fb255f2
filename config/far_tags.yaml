# tagvio configuration for workspaces whose tags are often first seen far away, small or face-on (the `dense`
# scene: 24 tags of 10-20 cm in a 4 x 4 x 4 m volume, seen from 1-4 m). Everything not set here keeps the library
# defaults (config/vi_sensor.yaml). Each difference and why:
#  - new_tags.max_rot_sigma 0.01 with new_tags.window_s 1.0: the single-view PnP of a far or small tag is far from
#    Gaussian (attitude errors of tens of degrees with one planar-pose basin wrong), and a tag entering from it with
#    a linearised prior made the dense measurement-level Monte Carlo overconfident by orders of magnitude. A tag
#    enters only with an attitude sigma below 0.01 rad, from one view or from the multi-view fit of its last 1 s
#    of views against cloned IMU poses (docs/filter.md, "New tags").
#  - startup.anchor_max_rot_sigma 0.02 and startup.window_s 1.0: the same for the tag that defines ref: the start
#    waits for a view of it with a well-determined attitude, and the start state is solved over the first second of
#    views and IMU instead of one PnP (docs/filter.md, "Start-up").
# Cost: the start and new tags come later (about 1 s, longer when the first views are far), and on sparse far tags
# (the `room` scene with fast motion) these gates make the filter overconfident (pose ANEES ~700x d over 10 runs
# x 60 s at measurement level, against 0.96 with the defaults); there the defaults are the right choice.

filter:
  new_tags:
    max_rot_sigma: 0.01
    window_s: 1.0
  startup:
    anchor_max_rot_sigma: 0.02
    window_s: 1.0
