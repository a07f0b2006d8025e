"""vlc_client.render_spec: one checked spec through JSON and the wire, with no simulator imported."""

import pytest

from vlc_client import proto
from vlc_client.render_spec import RenderSpec


def test_a_spec_survives_json_and_the_wire_unchanged():
    spec = RenderSpec(camera="topview", width=64, height=48, shadows=True)
    assert RenderSpec.from_dict(spec.to_dict()) == spec
    wire = proto.RenderSpec.FromString(spec.to_proto().SerializeToString())
    assert RenderSpec.from_proto(wire) == spec and wire.rotate_180 is False
    assert RenderSpec.served_in(proto.Status(render=spec.to_proto())) == spec


def test_multisampling_survives_json_and_the_wire_and_its_absence_means_mujocos_4():
    fast = RenderSpec(multisample=0)
    assert fast.to_dict()["multisample"] == 0 and RenderSpec.from_dict(fast.to_dict()) == fast
    assert RenderSpec.from_proto(proto.RenderSpec.FromString(fast.to_proto().SerializeToString())) == fast
    # What every dataset and checkpoint written before the field holds, and an older server sends:
    assert "multisample" not in RenderSpec().to_dict()  # so old files equal new ones, byte for byte
    assert RenderSpec.from_dict({"width": 96, "height": 96}).multisample == 4
    older = proto.RenderSpec(camera="corner", width=96, height=96, rotate_180=True)  # no field 7
    assert not older.HasField("multisample") and RenderSpec.from_proto(older).multisample == 4
    assert RenderSpec().to_proto().HasField("multisample")  # the wire says it always


def test_missing_fields_take_their_defaults():
    assert RenderSpec.from_dict({"width": 32}) == RenderSpec(width=32)
    assert RenderSpec.served_in(proto.Status()) is None  # no spec served: unset, not the defaults


@pytest.mark.parametrize(
    "data, says",
    [
        ({"camera": "sideways"}, "unknown camera"),
        ({"width": 8}, "bad resolution"),
        ({"height": "96"}, "bad resolution"),
        ({"shadows": "yes"}, "shadows must be true or false"),
        ({"multisample": 3}, "bad multisample=3"),
        ({"multisample": True}, "bad multisample=True"),
        ({"fov": 45}, "unknown render spec field(s) fov"),
        ({"camera": "corner", "rotate_180": False}, "contradicts camera"),
        ([96, 96], "a JSON object"),
    ],
)
def test_a_bad_spec_is_refused_with_what_is_wrong(data, says):
    with pytest.raises(ValueError, match=says.replace("(", r"\(").replace(")", r"\)")):
        RenderSpec.from_dict(data)


def test_a_wire_spec_whose_rotation_contradicts_its_camera_is_refused():
    with pytest.raises(ValueError, match="contradicts"):
        RenderSpec.from_proto(proto.RenderSpec(camera="corner", width=96, height=96, rotate_180=False))
