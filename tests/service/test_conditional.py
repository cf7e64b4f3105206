"""Conditional GET (`service.conditional`): one answer of If-None-Match for every ETag.

The arrays of rigs and estimators (``service.arrays.immutable_response``) and the
renderings of objects (tiles, IIIF images) both answer through `conditional_response`;
their HTTP behaviour is checked in test_api_rigs, test_api_estimators, test_objects_api
and test_objects_iiif, and here the rule itself on real requests.
"""

from __future__ import annotations

import pytest
from starlette.requests import Request
from starlette.responses import Response

from service.conditional import conditional_response, none_match, rendering_etag

TAG = '"0123abcd.json"'


def _request(if_none_match: str | None) -> Request:
    headers = [] if if_none_match is None else [(b"if-none-match", if_none_match.encode())]
    return Request({"type": "http", "method": "GET", "path": "/", "headers": headers})


class TestNoneMatch:
    @pytest.mark.parametrize(
        "given",
        [TAG, f"W/{TAG}", f'"other", {TAG}', f' "other" ,W/{TAG} ', "*"],
    )
    def test_a_list_naming_the_tag_or_a_star_matches(self, given: str) -> None:
        assert none_match(_request(given), TAG)

    @pytest.mark.parametrize("given", [None, "", '"other"', TAG.strip('"'), '"0123abcd.npy"'])
    def test_other_tags_or_none_do_not_match(self, given: str | None) -> None:
        assert not none_match(_request(given), TAG)


class TestConditionalResponse:
    def test_a_match_is_a_304_with_the_headers_and_no_body(self) -> None:
        built: list[int] = []

        def build() -> Response:
            built.append(1)
            return Response(b"body", media_type="text/plain")

        answer = conditional_response(_request(TAG), TAG, {"Vary": "Accept"}, build)
        assert answer.status_code == 304 and answer.body == b""
        assert answer.headers["etag"] == TAG and answer.headers["vary"] == "Accept"
        assert built == []  # the body is never built

    def test_no_match_builds_the_answer_and_adds_the_headers(self) -> None:
        answer = conditional_response(
            _request('"other"'),
            TAG,
            {"Cache-Control": "public, max-age=31536000, immutable"},
            lambda: Response(b"body", media_type="text/plain"),
        )
        assert answer.status_code == 200 and answer.body == b"body"
        assert answer.headers["etag"] == TAG
        assert answer.headers["cache-control"] == "public, max-age=31536000, immutable"


class TestRenderingEtag:
    def test_strong_quoted_and_order_independent(self) -> None:
        tag = rendering_etag({"object": "a", "tile": [9, 0, 0]})
        assert tag.startswith('"') and tag.endswith('"') and len(tag) == 34
        assert tag == rendering_etag({"tile": [9, 0, 0], "object": "a"})
        assert tag != rendering_etag({"object": "a", "tile": [9, 0, 1]})
