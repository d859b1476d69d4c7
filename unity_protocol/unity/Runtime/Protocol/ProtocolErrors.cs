using System;

namespace Bcssn.Sim.Protocol
{
    /// <summary>A message that cannot be encoded or decoded: a code, a message and, when one field is to blame, its dotted path.</summary>
    public class ProtocolException : Exception
    {
        /// <summary>Creates the error; <paramref name="field"/> is a dotted path such as "ego.x_m" or "agents.0.label".</summary>
        public ProtocolException(ErrorCode code, string message, string field = null)
            : base(WireEnum.ToWire(code) + ": " + message + (field != null ? " (field " + field + ")" : ""))
        {
            Code = code;
            Detail = message;
            Field = field;
        }

        /// <summary>What kind of failure.</summary>
        public ErrorCode Code { get; private set; }

        /// <summary>The human-readable reason, without the code and field.</summary>
        public string Detail { get; private set; }

        /// <summary>The dotted path of the offending field, or null.</summary>
        public string Field { get; private set; }
    }

    /// <summary>The peer speaks another protocol major version; nothing it sends can be trusted to parse.</summary>
    public sealed class VersionMismatchException : ProtocolException
    {
        /// <summary>Creates the error for a peer version <paramref name="theirs"/> against ours.</summary>
        public VersionMismatchException(string theirs, string ours, string reason)
            : base(ErrorCode.VersionMismatch, reason, "protocol_version")
        {
            TheirVersion = theirs;
            OurVersion = ours;
        }

        /// <summary>The version the peer announced.</summary>
        public string TheirVersion { get; private set; }

        /// <summary>The version this package speaks.</summary>
        public string OurVersion { get; private set; }
    }
}
