"""What every component kind must satisfy: registered, default config valid, builds, implements its protocol."""

from __future__ import annotations

from typing import Any, ClassVar

import pytest

from rac_core.build import build_component
from rac_core.config import CameraConfig
from rac_core.plugins import PluginHost
from rac_core.registry import BuildContext, Component, ComponentConfig, Registration, Registry


class ComponentContract:
    """Base contract. Subclasses set ``component`` and ``kind``; ``config`` holds extra fields.

    Fixtures available to subclasses: ``registry``, ``registration``, ``component_config``,
    ``context`` and ``built`` (the component built from ``config``).
    """

    component: ClassVar[Component]
    kind: ClassVar[str]
    config: ClassVar[dict[str, Any]] = {}

    @pytest.fixture(scope="class")
    @classmethod
    def registry(cls) -> Registry:
        host = PluginHost().load()
        conflict = host.registry.conflict(cls.component, cls.kind)
        assert conflict is None, conflict.describe() if conflict else ""
        owner = next((p for p in host.plugins if p.status == "failed"), None)
        assert (cls.component, cls.kind) in [k for p in host.plugins for k in p.kinds], (
            f"{cls.component} kind {cls.kind!r} is not registered by any installed plugin"
            + (f"; failed plugin {owner.name}: {owner.error}" if owner else "")
        )
        return host.registry

    @pytest.fixture(scope="class")
    @classmethod
    def registration(cls, registry: Registry) -> Registration[Any]:
        return registry.get(cls.component, cls.kind)

    @pytest.fixture(scope="class")
    @classmethod
    def component_config(cls, registration: Registration[Any]) -> ComponentConfig:
        return registration.config_model.model_validate({"kind": cls.kind, **cls.config})

    @pytest.fixture(scope="class")
    @classmethod
    def context(cls) -> BuildContext:
        return BuildContext(cameras=[CameraConfig().to_camera()])

    @pytest.fixture(scope="class")
    @classmethod
    def built(cls, component_config: ComponentConfig, context: BuildContext, registry: Registry) -> Any:
        return build_component(cls.component, component_config, context, registry)

    def test_registered_with_description(self, registration: Registration[Any]) -> None:
        assert registration.description, f"{self.kind!r} should register a one-line description"

    def test_config_rejects_unknown_fields(self, registration: Registration[Any]) -> None:
        from pydantic import ValidationError

        with pytest.raises(ValidationError):
            registration.config_model.model_validate({"kind": self.kind, **self.config, "no_such_field_xyz": 1})

    def test_builds(self, built: Any) -> None:
        assert built is not None
