<!-- Every shape, transform and emitter the loader supports, in one scene
     (host/src/scene/mitsuba/tests.rs checks what each becomes). -->
<scene version="2.1.0">
    <default name="spp" value="4"/>
    <default name="res" value="32"/>
    <default name="fov" value="45"/>
    <default name="integrator" value="path"/>
    <path value="meshes"/>
    <include filename="fragments_camera.xml"/>

    <integrator type="moment">
        <integrator type="$integrator">
            <integer name="max_depth" value="-1"/>
            <integer name="rr_depth" value="3"/>
        </integrator>
    </integrator>

    <bsdf type="diffuse" id="grey">
        <spectrum name="reflectance" value="0.5"/>
    </bsdf>
    <bsdf type="diffuse" id="tinted">
        <spectrum name="reflectance" value="400:0.1, 500:0.5, 600:0.9, 700:0.3"/>
    </bsdf>

    <shape type="rectangle">
        <transform name="to_world">
            <scale value="5"/>
        </transform>
        <ref id="grey"/>
    </shape>
    <shape type="sphere">
        <point name="center" value="-1.5, 0, 1"/>
        <float name="radius" value="0.5"/>
        <bsdf type="dielectric">
            <string name="int_ior" value="bk7"/>
            <float name="ext_ior" value="1.0"/>
        </bsdf>
    </shape>
    <shape type="cube">
        <transform name="to_world">
            <scale x="0.3" y="0.3" z="0.3"/>
            <rotate z="1" angle="45"/>
            <translate x="1.5" z="0.3"/>
        </transform>
        <ref id="tinted"/>
    </shape>
    <shape type="cylinder">
        <point name="p0" value="0, 1, 0"/>
        <point name="p1" value="0, 1, 1"/>
        <float name="radius" value="0.25"/>
        <bsdf type="conductor"/>
    </shape>
    <shape type="disk">
        <transform name="to_world">
            <matrix value="0.5 0 0 0  0 0.5 0 0  0 0 -1 3  0 0 0 1"/>
        </transform>
        <emitter type="area">
            <rgb name="radiance" value="4"/>
        </emitter>
    </shape>
    <shape type="ply">
        <string name="filename" value="tetra.ply"/>
        <boolean name="face_normals" value="true"/>
        <transform name="to_world">
            <translate value="0, -1.5, 0"/>
        </transform>
        <!-- a named reference: Mitsuba finds a shape's bsdf by its type, whatever its name -->
        <ref name="bsdf" id="grey"/>
    </shape>

    <shape type="shapegroup" id="pair">
        <shape type="obj">
            <string name="filename" value="quad.obj"/>
            <transform name="to_world">
                <scale value="0.1"/>
                <rotate x="1" angle="90"/>
            </transform>
            <ref id="grey"/>
        </shape>
    </shape>
    <shape type="instance">
        <ref id="pair"/>
        <transform name="to_world">
            <translate x="-1" y="-1" z="0.5"/>
        </transform>
    </shape>
    <shape type="instance">
        <ref id="pair"/>
        <transform name="to_world">
            <translate x="1" y="-1" z="0.5"/>
        </transform>
    </shape>

    <emitter type="directional">
        <vector name="direction" value="0, 0, -1"/>
        <spectrum name="irradiance" value="1"/>
    </emitter>
    <emitter type="constant">
        <rgb name="radiance" value="0.1"/>
    </emitter>
</scene>
