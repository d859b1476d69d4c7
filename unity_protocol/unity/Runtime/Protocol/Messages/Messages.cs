namespace Bcssn.Sim.Protocol
{
    // The message classes, their fields and enums are generated from the JSON Schema into Messages.g.cs
    // (`bcssn-sim protocol csharp --write`); this file holds what the schema cannot say.

    /// <summary>
    /// A top-level message. Its type tag (<see cref="Kind"/>) travels in the header's "type"; every body starts
    /// with the sender's protocol_version. Positions are in the planner frame (right-handed, x forward, y left, z up).
    /// </summary>
    public abstract partial class Message : IWireObject
    {
        /// <summary>The sender's protocol version (semver).</summary>
        public string ProtocolVersion { get; set; } = WireVersion.Current;

        /// <summary>The header "type": "observation", "map", "hello", "server_info", "action", "episode_end" or "error".</summary>
        public abstract string Kind { get; }

        /// <inheritdoc/>
        public void WriteFields(WireWriter writer)
        {
            writer.Text("protocol_version", ProtocolVersion);
            WriteBody(writer);
        }

        /// <summary>Writes the fields after protocol_version, in the Python model's order.</summary>
        protected abstract void WriteBody(WireWriter writer);
    }

    public sealed partial class Observation
    {
        /// <summary>The shape a pre-rendered raster must have: 224 x 224 x 5.</summary>
        public static readonly int[] RasterShape = { 224, 224, 5 };

        /// <summary>The raster, when there is one, has <see cref="RasterShape"/> (the schema says float32, not the shape).</summary>
        partial void OnRead(WireReader reader)
        {
            if (Raster != null && string.Join(",", Raster.Shape) != string.Join(",", RasterShape))
                throw new ProtocolException(ErrorCode.Invalid, "raster must be float32 of shape 224 x 224 x 5", reader.FieldPath("raster"));
        }
    }

    public sealed partial class ActionMessage
    {
        /// <summary>Waypoints per trajectory.</summary>
        public const int TrajectorySteps = 12;
    }
}
