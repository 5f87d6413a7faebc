# Prints the camera rays of host/src/scene/camera.rs's MITSUBA_RAYS test constants:
# /work/mi-venv/bin/python scripts/mitsuba_camera_rays.py (Mitsuba 3.9.1, scalar_rgb).
import mitsuba as mi
import numpy as np
mi.set_variant('scalar_rgb')
T = mi.ScalarTransform4f
def sensor(kind, film=(64,48), crop=None, to_world=None, **kw):
    f = {'type':'hdrfilm','width':film[0],'height':film[1]}
    if crop:
        f.update(crop_offset_x=crop[0][0], crop_offset_y=crop[0][1], crop_width=crop[1][0], crop_height=crop[1][1])
    d = {'type':kind,'film':f,'to_world': to_world or T().look_at(origin=[1,2,3], target=[0,0.5,0], up=[0,1,0])}
    d.update(kw)
    return mi.load_dict(d)
cases = {
 'x': sensor('perspective', fov=45, fov_axis='x'),
 'y': sensor('perspective', fov=45, fov_axis='y'),
 'diagonal': sensor('perspective', fov=45, fov_axis='diagonal'),
 'smaller': sensor('perspective', film=(48,64), fov=45, fov_axis='smaller'),
 'larger': sensor('perspective', film=(48,64), fov=45, fov_axis='larger'),
 'principal': sensor('perspective', fov=45, principal_point_offset_x=0.1, principal_point_offset_y=-0.05),
 'crop': sensor('perspective', fov=45, crop=((8,4),(32,24))),
 'near': sensor('perspective', fov=45, near_clip=2.0),
 'ortho': sensor('orthographic', near_clip=0.5, to_world=T().look_at(origin=[1,2,3], target=[0,0.5,0], up=[0,1,0]) @ T().scale([2,3,1])),
}
for name, s in cases.items():
    w, h = s.film().crop_size()
    for (sx, sy) in [(0,0),(w,h),(w/2,h/2),(10.25,7.5)]:
        ray, _ = s.sample_ray(0, 0.5, mi.Point2f(sx/w, sy/h), mi.Point2f(0.5,0.5))
        f = lambda v: np.format_float_positional(np.float32(v))  # shortest f32 literal
        o = ', '.join(f(ray.o[i]) for i in range(3))
        d = ', '.join(f(ray.d[i]) for i in range(3))
        print(f'("{name}", [{float(sx)}, {float(sy)}], [{o}], [{d}]),')
