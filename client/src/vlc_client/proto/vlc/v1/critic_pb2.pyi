from google.protobuf.internal import containers as _containers
from google.protobuf.internal import enum_type_wrapper as _enum_type_wrapper
from google.protobuf import descriptor as _descriptor
from google.protobuf import message as _message
from collections.abc import Iterable as _Iterable, Mapping as _Mapping
from typing import ClassVar as _ClassVar, Optional as _Optional, Union as _Union

DESCRIPTOR: _descriptor.FileDescriptor

class ErrorCode(int, metaclass=_enum_type_wrapper.EnumTypeWrapper):
    __slots__ = ()
    ERROR_CODE_UNSPECIFIED: _ClassVar[ErrorCode]
    ERROR_CODE_UNDECODABLE: _ClassVar[ErrorCode]
    ERROR_CODE_BAD_IMAGE: _ClassVar[ErrorCode]
    ERROR_CODE_MISSING_CAPTION: _ClassVar[ErrorCode]
    ERROR_CODE_STEP_GAP: _ClassVar[ErrorCode]
    ERROR_CODE_STEP_ORDER: _ClassVar[ErrorCode]
    ERROR_CODE_UNKNOWN_EPISODE: _ClassVar[ErrorCode]
    ERROR_CODE_CAPTION_CHANGED: _ClassVar[ErrorCode]
    ERROR_CODE_PAYLOAD_TOO_LARGE: _ClassVar[ErrorCode]
    ERROR_CODE_NON_FINITE: _ClassVar[ErrorCode]
    ERROR_CODE_TOO_MANY_EPISODES: _ClassVar[ErrorCode]
    ERROR_CODE_OVERLOADED: _ClassVar[ErrorCode]
    ERROR_CODE_INTERNAL: _ClassVar[ErrorCode]
    ERROR_CODE_BAD_REQUEST: _ClassVar[ErrorCode]
    ERROR_CODE_NOT_FOUND: _ClassVar[ErrorCode]
ERROR_CODE_UNSPECIFIED: ErrorCode
ERROR_CODE_UNDECODABLE: ErrorCode
ERROR_CODE_BAD_IMAGE: ErrorCode
ERROR_CODE_MISSING_CAPTION: ErrorCode
ERROR_CODE_STEP_GAP: ErrorCode
ERROR_CODE_STEP_ORDER: ErrorCode
ERROR_CODE_UNKNOWN_EPISODE: ErrorCode
ERROR_CODE_CAPTION_CHANGED: ErrorCode
ERROR_CODE_PAYLOAD_TOO_LARGE: ErrorCode
ERROR_CODE_NON_FINITE: ErrorCode
ERROR_CODE_TOO_MANY_EPISODES: ErrorCode
ERROR_CODE_OVERLOADED: ErrorCode
ERROR_CODE_INTERNAL: ErrorCode
ERROR_CODE_BAD_REQUEST: ErrorCode
ERROR_CODE_NOT_FOUND: ErrorCode

class Image(_message.Message):
    __slots__ = ("height", "width", "encoding", "step", "data")
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    ENCODING_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    height: int
    width: int
    encoding: str
    step: int
    data: bytes
    def __init__(self, height: _Optional[int] = ..., width: _Optional[int] = ..., encoding: _Optional[str] = ..., step: _Optional[int] = ..., data: _Optional[bytes] = ...) -> None: ...

class Observation(_message.Message):
    __slots__ = ("actor_id", "episode_id", "step", "caption", "image", "stamp_ns", "last", "success", "server_id")
    ACTOR_ID_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    CAPTION_FIELD_NUMBER: _ClassVar[int]
    IMAGE_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    LAST_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    SERVER_ID_FIELD_NUMBER: _ClassVar[int]
    actor_id: str
    episode_id: str
    step: int
    caption: str
    image: Image
    stamp_ns: int
    last: bool
    success: bool
    server_id: str
    def __init__(self, actor_id: _Optional[str] = ..., episode_id: _Optional[str] = ..., step: _Optional[int] = ..., caption: _Optional[str] = ..., image: _Optional[_Union[Image, _Mapping]] = ..., stamp_ns: _Optional[int] = ..., last: _Optional[bool] = ..., success: _Optional[bool] = ..., server_id: _Optional[str] = ...) -> None: ...

class Reward(_message.Message):
    __slots__ = ("actor_id", "episode_id", "step", "reward", "score", "model_version", "stamp_ns", "server_us", "server_id")
    ACTOR_ID_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    REWARD_FIELD_NUMBER: _ClassVar[int]
    SCORE_FIELD_NUMBER: _ClassVar[int]
    MODEL_VERSION_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SERVER_US_FIELD_NUMBER: _ClassVar[int]
    SERVER_ID_FIELD_NUMBER: _ClassVar[int]
    actor_id: str
    episode_id: str
    step: int
    reward: float
    score: float
    model_version: str
    stamp_ns: int
    server_us: int
    server_id: str
    def __init__(self, actor_id: _Optional[str] = ..., episode_id: _Optional[str] = ..., step: _Optional[int] = ..., reward: _Optional[float] = ..., score: _Optional[float] = ..., model_version: _Optional[str] = ..., stamp_ns: _Optional[int] = ..., server_us: _Optional[int] = ..., server_id: _Optional[str] = ...) -> None: ...

class Error(_message.Message):
    __slots__ = ("actor_id", "episode_id", "step", "code", "message", "stamp_ns", "server_id")
    ACTOR_ID_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    STEP_FIELD_NUMBER: _ClassVar[int]
    CODE_FIELD_NUMBER: _ClassVar[int]
    MESSAGE_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    SERVER_ID_FIELD_NUMBER: _ClassVar[int]
    actor_id: str
    episode_id: str
    step: int
    code: ErrorCode
    message: str
    stamp_ns: int
    server_id: str
    def __init__(self, actor_id: _Optional[str] = ..., episode_id: _Optional[str] = ..., step: _Optional[int] = ..., code: _Optional[_Union[ErrorCode, str]] = ..., message: _Optional[str] = ..., stamp_ns: _Optional[int] = ..., server_id: _Optional[str] = ...) -> None: ...

class ScoreRequest(_message.Message):
    __slots__ = ("caption", "frames")
    CAPTION_FIELD_NUMBER: _ClassVar[int]
    FRAMES_FIELD_NUMBER: _ClassVar[int]
    caption: str
    frames: _containers.RepeatedCompositeFieldContainer[Image]
    def __init__(self, caption: _Optional[str] = ..., frames: _Optional[_Iterable[_Union[Image, _Mapping]]] = ...) -> None: ...

class ScoreReply(_message.Message):
    __slots__ = ("scores", "rewards", "model_version", "server_us", "error")
    SCORES_FIELD_NUMBER: _ClassVar[int]
    REWARDS_FIELD_NUMBER: _ClassVar[int]
    MODEL_VERSION_FIELD_NUMBER: _ClassVar[int]
    SERVER_US_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    scores: _containers.RepeatedScalarFieldContainer[float]
    rewards: _containers.RepeatedScalarFieldContainer[float]
    model_version: str
    server_us: int
    error: Error
    def __init__(self, scores: _Optional[_Iterable[float]] = ..., rewards: _Optional[_Iterable[float]] = ..., model_version: _Optional[str] = ..., server_us: _Optional[int] = ..., error: _Optional[_Union[Error, _Mapping]] = ...) -> None: ...

class Status(_message.Message):
    __slots__ = ("server_id", "model_version", "device", "live_episodes", "queue_depth", "observations", "rewards", "errors", "latency_p50_ms", "latency_p99_ms", "uptime_s", "mean_batch_size", "state_bytes", "dropped", "render_json", "render", "max_payload_bytes")
    SERVER_ID_FIELD_NUMBER: _ClassVar[int]
    MODEL_VERSION_FIELD_NUMBER: _ClassVar[int]
    DEVICE_FIELD_NUMBER: _ClassVar[int]
    LIVE_EPISODES_FIELD_NUMBER: _ClassVar[int]
    QUEUE_DEPTH_FIELD_NUMBER: _ClassVar[int]
    OBSERVATIONS_FIELD_NUMBER: _ClassVar[int]
    REWARDS_FIELD_NUMBER: _ClassVar[int]
    ERRORS_FIELD_NUMBER: _ClassVar[int]
    LATENCY_P50_MS_FIELD_NUMBER: _ClassVar[int]
    LATENCY_P99_MS_FIELD_NUMBER: _ClassVar[int]
    UPTIME_S_FIELD_NUMBER: _ClassVar[int]
    MEAN_BATCH_SIZE_FIELD_NUMBER: _ClassVar[int]
    STATE_BYTES_FIELD_NUMBER: _ClassVar[int]
    DROPPED_FIELD_NUMBER: _ClassVar[int]
    RENDER_JSON_FIELD_NUMBER: _ClassVar[int]
    RENDER_FIELD_NUMBER: _ClassVar[int]
    MAX_PAYLOAD_BYTES_FIELD_NUMBER: _ClassVar[int]
    server_id: str
    model_version: str
    device: str
    live_episodes: int
    queue_depth: int
    observations: int
    rewards: int
    errors: int
    latency_p50_ms: float
    latency_p99_ms: float
    uptime_s: float
    mean_batch_size: float
    state_bytes: int
    dropped: int
    render_json: str
    render: RenderSpec
    max_payload_bytes: int
    def __init__(self, server_id: _Optional[str] = ..., model_version: _Optional[str] = ..., device: _Optional[str] = ..., live_episodes: _Optional[int] = ..., queue_depth: _Optional[int] = ..., observations: _Optional[int] = ..., rewards: _Optional[int] = ..., errors: _Optional[int] = ..., latency_p50_ms: _Optional[float] = ..., latency_p99_ms: _Optional[float] = ..., uptime_s: _Optional[float] = ..., mean_batch_size: _Optional[float] = ..., state_bytes: _Optional[int] = ..., dropped: _Optional[int] = ..., render_json: _Optional[str] = ..., render: _Optional[_Union[RenderSpec, _Mapping]] = ..., max_payload_bytes: _Optional[int] = ...) -> None: ...

class RenderSpec(_message.Message):
    __slots__ = ("camera", "width", "height", "shadows", "reflections", "rotate_180", "multisample")
    CAMERA_FIELD_NUMBER: _ClassVar[int]
    WIDTH_FIELD_NUMBER: _ClassVar[int]
    HEIGHT_FIELD_NUMBER: _ClassVar[int]
    SHADOWS_FIELD_NUMBER: _ClassVar[int]
    REFLECTIONS_FIELD_NUMBER: _ClassVar[int]
    ROTATE_180_FIELD_NUMBER: _ClassVar[int]
    MULTISAMPLE_FIELD_NUMBER: _ClassVar[int]
    camera: str
    width: int
    height: int
    shadows: bool
    reflections: bool
    rotate_180: bool
    multisample: int
    def __init__(self, camera: _Optional[str] = ..., width: _Optional[int] = ..., height: _Optional[int] = ..., shadows: _Optional[bool] = ..., reflections: _Optional[bool] = ..., rotate_180: _Optional[bool] = ..., multisample: _Optional[int] = ...) -> None: ...

class CheckpointFile(_message.Message):
    __slots__ = ("name", "size", "sha256")
    NAME_FIELD_NUMBER: _ClassVar[int]
    SIZE_FIELD_NUMBER: _ClassVar[int]
    SHA256_FIELD_NUMBER: _ClassVar[int]
    name: str
    size: int
    sha256: str
    def __init__(self, name: _Optional[str] = ..., size: _Optional[int] = ..., sha256: _Optional[str] = ...) -> None: ...

class CheckpointAnnounce(_message.Message):
    __slots__ = ("version", "files", "chunk_size", "config_json", "source", "stamp_ns")
    VERSION_FIELD_NUMBER: _ClassVar[int]
    FILES_FIELD_NUMBER: _ClassVar[int]
    CHUNK_SIZE_FIELD_NUMBER: _ClassVar[int]
    CONFIG_JSON_FIELD_NUMBER: _ClassVar[int]
    SOURCE_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    version: str
    files: _containers.RepeatedCompositeFieldContainer[CheckpointFile]
    chunk_size: int
    config_json: str
    source: str
    stamp_ns: int
    def __init__(self, version: _Optional[str] = ..., files: _Optional[_Iterable[_Union[CheckpointFile, _Mapping]]] = ..., chunk_size: _Optional[int] = ..., config_json: _Optional[str] = ..., source: _Optional[str] = ..., stamp_ns: _Optional[int] = ...) -> None: ...

class ChunkRequest(_message.Message):
    __slots__ = ("version", "file", "index")
    VERSION_FIELD_NUMBER: _ClassVar[int]
    FILE_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    version: str
    file: str
    index: int
    def __init__(self, version: _Optional[str] = ..., file: _Optional[str] = ..., index: _Optional[int] = ...) -> None: ...

class Chunk(_message.Message):
    __slots__ = ("version", "file", "index", "count", "data", "error")
    VERSION_FIELD_NUMBER: _ClassVar[int]
    FILE_FIELD_NUMBER: _ClassVar[int]
    INDEX_FIELD_NUMBER: _ClassVar[int]
    COUNT_FIELD_NUMBER: _ClassVar[int]
    DATA_FIELD_NUMBER: _ClassVar[int]
    ERROR_FIELD_NUMBER: _ClassVar[int]
    version: str
    file: str
    index: int
    count: int
    data: bytes
    error: Error
    def __init__(self, version: _Optional[str] = ..., file: _Optional[str] = ..., index: _Optional[int] = ..., count: _Optional[int] = ..., data: _Optional[bytes] = ..., error: _Optional[_Union[Error, _Mapping]] = ...) -> None: ...

class EpisodeFeatures(_message.Message):
    __slots__ = ("actor_id", "episode_id", "caption", "model_version", "success", "first_success_step", "steps", "feature_shape", "features", "feature_spec_json", "scores", "server_id", "stamp_ns")
    ACTOR_ID_FIELD_NUMBER: _ClassVar[int]
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    CAPTION_FIELD_NUMBER: _ClassVar[int]
    MODEL_VERSION_FIELD_NUMBER: _ClassVar[int]
    SUCCESS_FIELD_NUMBER: _ClassVar[int]
    FIRST_SUCCESS_STEP_FIELD_NUMBER: _ClassVar[int]
    STEPS_FIELD_NUMBER: _ClassVar[int]
    FEATURE_SHAPE_FIELD_NUMBER: _ClassVar[int]
    FEATURES_FIELD_NUMBER: _ClassVar[int]
    FEATURE_SPEC_JSON_FIELD_NUMBER: _ClassVar[int]
    SCORES_FIELD_NUMBER: _ClassVar[int]
    SERVER_ID_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    actor_id: str
    episode_id: str
    caption: str
    model_version: str
    success: bool
    first_success_step: int
    steps: int
    feature_shape: _containers.RepeatedScalarFieldContainer[int]
    features: bytes
    feature_spec_json: str
    scores: _containers.RepeatedScalarFieldContainer[float]
    server_id: str
    stamp_ns: int
    def __init__(self, actor_id: _Optional[str] = ..., episode_id: _Optional[str] = ..., caption: _Optional[str] = ..., model_version: _Optional[str] = ..., success: _Optional[bool] = ..., first_success_step: _Optional[int] = ..., steps: _Optional[int] = ..., feature_shape: _Optional[_Iterable[int]] = ..., features: _Optional[bytes] = ..., feature_spec_json: _Optional[str] = ..., scores: _Optional[_Iterable[float]] = ..., server_id: _Optional[str] = ..., stamp_ns: _Optional[int] = ...) -> None: ...

class Relabel(_message.Message):
    __slots__ = ("model_version", "episodes", "stamp_ns")
    MODEL_VERSION_FIELD_NUMBER: _ClassVar[int]
    EPISODES_FIELD_NUMBER: _ClassVar[int]
    STAMP_NS_FIELD_NUMBER: _ClassVar[int]
    model_version: str
    episodes: _containers.RepeatedCompositeFieldContainer[RelabelledEpisode]
    stamp_ns: int
    def __init__(self, model_version: _Optional[str] = ..., episodes: _Optional[_Iterable[_Union[RelabelledEpisode, _Mapping]]] = ..., stamp_ns: _Optional[int] = ...) -> None: ...

class RelabelledEpisode(_message.Message):
    __slots__ = ("episode_id", "scores", "served_by")
    EPISODE_ID_FIELD_NUMBER: _ClassVar[int]
    SCORES_FIELD_NUMBER: _ClassVar[int]
    SERVED_BY_FIELD_NUMBER: _ClassVar[int]
    episode_id: str
    scores: _containers.RepeatedScalarFieldContainer[float]
    served_by: str
    def __init__(self, episode_id: _Optional[str] = ..., scores: _Optional[_Iterable[float]] = ..., served_by: _Optional[str] = ...) -> None: ...
