"""``python -m services.vlm_gateway``: the VLM gateway service."""

import argparse
import sys

from services.common.runtime import service_main
from services.vlm_gateway.config import add_vlm_args, gateway_config
from services.vlm_gateway.service import VlmGatewayService


def build(args: argparse.Namespace) -> VlmGatewayService:
    return VlmGatewayService(gateway_config(args), args.instance)


if __name__ == "__main__":
    sys.exit(service_main("torc VLM gateway service", build, add_vlm_args))
