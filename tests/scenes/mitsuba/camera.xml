<!-- The sensor of Mitsuba's floating_sphere render test, written out here: no fov, so the
     default 50 mm focal length (a diagonal field of view), 48 x 48 pixels, a lookat with +z up.
     host/src/scene/mitsuba/tests.rs compares its primary rays with Mitsuba's. -->
<scene version="3.0.0">
    <sensor type="perspective">
        <transform name="to_world">
            <lookat origin="0,-5,1  " target="0, 0,.5" up="0, 0,1  "/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="32"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="48"/>
            <integer name="height" value="32"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <shape type="sphere"/>
</scene>
