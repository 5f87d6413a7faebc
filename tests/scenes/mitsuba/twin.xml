<!-- The twin of twin.toml in Mitsuba 3's format (host/src/scene/mitsuba/tests.rs). -->
<scene version="3.0.0">
    <default name="spp" value="8"/>
    <integrator type="path">
        <!-- Mitsuba counts the camera vertex and the primary hit: tessera's 3 -->
        <integer name="max_depth" value="5"/>
    </integrator>
    <sensor type="perspective">
        <float name="fov" value="40"/>
        <string name="fov_axis" value="y"/>
        <transform name="to_world">
            <lookat origin="0, 1, 5" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="independent">
            <integer name="sample_count" value="$spp"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="32"/>
            <integer name="height" value="24"/>
            <rfilter type="box"/>
        </film>
    </sensor>
    <bsdf type="twosided" id="floor">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.6 0.5 0.4"/>
        </bsdf>
    </bsdf>
    <shape type="obj">
        <string name="filename" value="meshes/quad.obj"/>
        <ref id="floor"/>
    </shape>
    <emitter type="point">
        <point name="position" x="0" y="3" z="1"/>
        <rgb name="intensity" value="5, 4, 3"/>
    </emitter>
</scene>
