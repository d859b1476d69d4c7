using System.Collections.Generic;
using System.Text;
using Bcssn.Sim.Protocol;
using NUnit.Framework;

namespace Bcssn.Sim.Tests
{
    /// <summary>Typed refusals: what is wrong, with which code and field.</summary>
    [TestFixture]
    public class CodecRefusalTests
    {
        [Test]
        public void AnotherMajorVersionIsAVersionMismatch()
        {
            var info = (ServerInfo)GoldenVectors.Build("server_info");
            info.ProtocolVersion = "2.0.0";
            var refusal = Assert.Throws<VersionMismatchException>(() => Codec.Decode(Codec.Encode(info)));
            Assert.AreEqual(ErrorCode.VersionMismatch, refusal.Code);
            Assert.AreEqual("protocol_version", refusal.Field);
            Assert.AreEqual("2.0.0", refusal.TheirVersion);
        }

        [Test]
        public void AnotherMinorVersionIsAccepted()
        {
            var info = (ServerInfo)GoldenVectors.Build("server_info");
            info.ProtocolVersion = "1.7.3";
            Assert.AreEqual("1.7.3", Codec.Decode<ServerInfo>(Codec.Encode(info)).ProtocolVersion);
        }

        [TestCase("1.0")]
        [TestCase("one.0.0")]
        [TestCase("1.0.0-rc1")]
        public void AMalformedVersionIsAVersionMismatch(string version)
        {
            Assert.Throws<VersionMismatchException>(() => WireVersion.CheckCompatible(version));
        }

        [Test]
        public void NaNIsRefusedOnEncodeWithItsFieldPath()
        {
            var observation = (Observation)GoldenVectors.Build("observation");
            observation.Agents[1].XM = double.NaN;
            var error = Assert.Throws<ProtocolException>(() => Codec.Encode(observation));
            Assert.AreEqual(ErrorCode.NonFinite, error.Code);
            Assert.AreEqual("agents.1.x_m", error.Field);
        }

        [Test]
        public void NaNInARasterIsRefused()
        {
            var observation = (Observation)GoldenVectors.Build("observation_raster");
            observation.Raster.Values[17] = float.NaN;
            Assert.AreEqual(ErrorCode.NonFinite, Assert.Throws<ProtocolException>(() => Codec.Encode(observation)).Code);
        }

        [Test]
        public void BadMagicAndTruncationAreMalformed()
        {
            byte[] golden = GoldenVectors.Bytes("hello");
            var badMagic = (byte[])golden.Clone();
            badMagic[0] = (byte)'X';
            Assert.AreEqual(ErrorCode.Malformed, Assert.Throws<ProtocolException>(() => Codec.Decode(badMagic)).Code);
            var truncated = new byte[golden.Length - 10];
            System.Array.Copy(golden, truncated, truncated.Length);
            Assert.AreEqual(ErrorCode.Malformed, Assert.Throws<ProtocolException>(() => Codec.Decode(truncated)).Code);
            Assert.IsNull(Codec.PeekType(truncated));
            Assert.AreEqual("hello", Codec.PeekType(golden));
        }

        [Test]
        public void OversizedMessagesAreRefused()
        {
            byte[] raster = GoldenVectors.Bytes("observation_raster");
            Assert.AreEqual(ErrorCode.Oversized, Assert.Throws<ProtocolException>(() => Codec.Decode(raster, 1000)).Code);
        }

        [Test]
        public void AMissingRequiredFieldIsInvalidWithItsPath()
        {
            byte[] bytes = WithBody("observation", "{\"protocol_version\":\"1.0.0\",\"world_id\":\"w\",\"episode_id\":0,\"step\":0,\"sim_time_s\":0.0,\"ego\":{\"x_m\":0.0,\"yaw_rad\":0.0,\"vx_mps\":0.0,\"vy_mps\":0.0}}");
            var error = Assert.Throws<ProtocolException>(() => Codec.Decode(bytes));
            Assert.AreEqual(ErrorCode.Invalid, error.Code);
            Assert.AreEqual("ego.y_m", error.Field);
        }

        [Test]
        public void AnUnknownLabelIsInvalid()
        {
            string body = "{\"protocol_version\":\"1.0.0\",\"world_id\":\"w\",\"episode_id\":0,\"step\":0,\"sim_time_s\":0.0,\"ego\":{\"x_m\":0.0,\"y_m\":0.0,\"yaw_rad\":0.0,\"vx_mps\":0.0,\"vy_mps\":0.0},\"agents\":[{\"track_id\":1,\"x_m\":1.0,\"y_m\":1.0,\"yaw_rad\":0.0,\"length_m\":1.0,\"width_m\":1.0,\"label\":\"tank\"}]}";
            var error = Assert.Throws<ProtocolException>(() => Codec.Decode(WithBody("observation", body)));
            Assert.AreEqual("agents.0.label", error.Field);
        }

        [Test]
        public void AnUnknownTypeIsMalformed()
        {
            var error = Assert.Throws<ProtocolException>(() => Codec.Decode(WithBody("telemetry", "{\"protocol_version\":\"1.0.0\"}")));
            Assert.AreEqual(ErrorCode.Malformed, error.Code);
            Assert.AreEqual("type", error.Field);
        }

        [Test]
        public void ActionsNeedTwelveWaypoints()
        {
            var action = (ActionMessage)GoldenVectors.Build("action");
            action.TrajectoryWorld.RemoveAt(0);
            var error = Assert.Throws<ProtocolException>(() => Codec.Decode(Codec.Encode(action)));
            Assert.AreEqual("trajectory_world", error.Field);
        }

        [Test]
        public void OptionalFieldsAreOmittedWhenNull()
        {
            byte[] bytes = Codec.Encode(new ErrorMessage { WorldId = "w", Code = ErrorCode.Internal, Text = "boom" });
            string header = Encoding.UTF8.GetString(bytes, 8, bytes.Length - 8);
            Assert.AreEqual("{\"type\":\"error\",\"body\":{\"protocol_version\":\"" + WireVersion.Current + "\",\"world_id\":\"w\",\"code\":\"internal\",\"message\":\"boom\"},\"arrays\":[]}", header);
        }

        [Test]
        public void KeysAreThoseOfKeysPyAndWorldIdsAreSingleKeyChunks()
        {
            Assert.AreEqual("bcssn/v1/server/info", Keys.ServerInfo);
            Assert.AreEqual("bcssn/v1/world/unity-1/alive", Keys.Alive("unity-1"));
            Assert.AreEqual("bcssn/v1/world/unity-1/observation", Keys.Observation("unity-1"));
            Assert.AreEqual("bcssn/v1/world/unity-1/action", Keys.Action("unity-1"));
            Assert.AreEqual("bcssn/v1/world/unity-1/map", Keys.Map("unity-1"));
            Assert.AreEqual("bcssn/v1/world/unity-1/step", Keys.Step("unity-1"));
            Assert.AreEqual("bcssn/v1/world/unity-1/episode", Keys.Episode("unity-1"));
            Assert.AreEqual("bcssn/v1/world/unity-1/error", Keys.Error("unity-1"));
            foreach (string bad in new List<string> { "", "a/b", "a*", "a b", "a$", "a?", "a#", new string('x', 65) })
                Assert.Throws<System.ArgumentException>(() => Keys.Alive(bad), bad);
        }

        private static byte[] WithBody(string type, string body)
        {
            byte[] header = Encoding.UTF8.GetBytes("{\"type\":\"" + type + "\",\"body\":" + body + ",\"arrays\":[]}");
            var bytes = new byte[8 + header.Length];
            Encoding.ASCII.GetBytes("BCSN").CopyTo(bytes, 0);
            bytes[4] = (byte)header.Length;
            bytes[5] = (byte)(header.Length >> 8);
            header.CopyTo(bytes, 8);
            return bytes;
        }
    }
}
