<!-- Included by shapes.xml: the sensor, with the parameters it takes from there. -->
<scene version="3.0.0">
    <sensor type="perspective">
        <float name="fov" value="$fov"/>
        <string name="fov_axis" value="smaller"/>
        <transform name="to_world">
            <lookat origin="0, -6, 2" target="0, 0, 0.5" up="0, 0, 1"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="$res"/>
            <integer name="height" value="24"/>
            <string name="pixel_format" value="rgb"/>
            <rfilter type="box"/>
        </film>
    </sensor>
</scene>
